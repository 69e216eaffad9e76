//! ROS 2 `.db3` recordings (rosbag2's SQLite storage, CDR messages) as librealsense from 2.58
//! writes them: images as `sensor_msgs/CompressedImage` (`…/image/data/compressed`, PNG) or,
//! uncompressed, `sensor_msgs/Image` (`…/image/data`), their stamps the recording's clock; the
//! frame's own timestamp and time domain in `…/image/metadata`, and the camera's description
//! as `std_msgs/String` in librealsense's `key=value;…` form: `…/<Stream>_<i>/camera_info`
//! (size and K), `…/tf/ref_<n>` (reference stream → this one, the rotation column-major),
//! `…/option/Depth_Units/value`.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use osil_shared::frame_source::TimeDomain;

use super::cdr::Cdr;
use super::pixels::{colour_from_png, colour_from_raw, depth_from_png, depth_from_raw, RawImage};
use super::sqlite::{Database, Value};
use super::{Parsed, Pinhole, StreamKind, Streams};

/// The streams of the `.db3` at `path`.
pub fn read(path: &Path) -> Parsed<Streams> {
    for side in ["-journal", "-wal"] {
        let mut name = path.as_os_str().to_owned();
        name.push(side);
        if Path::new(&name).exists() {
            return Err(format!(
                "{} lies beside it: the recording was not finished (its writer stopped mid-write)",
                Path::new(&name).display()
            ));
        }
    }
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
    let db = Database::new(bytes)?;
    let mut topics = std::collections::HashMap::new();
    for row in db.table("topics")? {
        if let [Value::Integer(id), Value::Text(name), Value::Text(kind), ..] = &row[..] {
            topics.insert(*id, (name.clone(), kind.clone()));
        }
    }
    let mut streams = Streams::default();
    let mut metadata: [Vec<(f64, Option<TimeDomain>)>; 2] = Default::default();
    for row in db.table("messages")? {
        let (Some(topic), Some(data)) = (row.get(1).and_then(Value::integer), row.get(3)) else {
            return Err("a message row has no topic_id or data".into());
        };
        let Some((name, kind)) = topics.get(&topic) else {
            return Err(format!(
                "a message names topic {topic}, which is not in `topics`"
            ));
        };
        let data = data.blob().ok_or("a message's data is not a BLOB")?;
        take(&mut streams, &mut metadata, name, kind, data)
            .map_err(|e| format!("topic {name}: {e}"))?;
    }
    stamp(&mut streams, metadata)?;
    Ok(streams)
}

/// Keeps the message `data` of `topic` (of ROS type `kind`) if it is one the recording
/// needs; frame metadata goes to `metadata`, per stream, in order.
fn take(
    streams: &mut Streams,
    metadata: &mut [Vec<(f64, Option<TimeDomain>)>; 2],
    topic: &str,
    kind: &str,
    data: &[u8],
) -> Parsed<()> {
    let mut cdr = Cdr::new(data)?;
    let Some((stream, rest)) = StreamKind::of_topic(topic) else {
        if super::is_depth_units_topic(topic) && kind == "std_msgs/msg/String" {
            let text = cdr.string()?;
            let units = text
                .trim()
                .parse()
                .map_err(|_| format!("depth units {text:?} are not a number"))?;
            streams.depth_units = Some(units);
        }
        return Ok(());
    };
    match (rest, kind) {
        ("image/data", "sensor_msgs/msg/Image") => {
            let raw = raw_image(&mut cdr)?;
            streams.push_image(
                stream,
                f64::NAN,
                || colour_from_raw(&raw),
                || depth_from_raw(&raw),
            )?;
        }
        (
            "image/data/compressed" | "image/data/compressedDepth",
            "sensor_msgs/msg/CompressedImage",
        ) => {
            cdr.header()?;
            let format = cdr.string()?;
            let data = cdr.bytes()?;
            streams.push_image(
                stream,
                f64::NAN,
                || colour_from_png(&format, data),
                || depth_from_png(&format, data),
            )?;
        }
        ("image/metadata", "std_msgs/msg/String") => {
            metadata[stream as usize].push(frame_metadata(&cdr.string()?)?);
        }
        ("camera_info", "std_msgs/msg/String") => {
            streams.info_mut(stream).pinhole = Some(pinhole(&cdr.string()?)?);
        }
        (tf, "std_msgs/msg/String") if tf.starts_with("tf/") => {
            streams.info_mut(stream).from_reference = Some(extrinsic(&cdr.string()?)?);
        }
        _ => {}
    }
    Ok(())
}

/// A `sensor_msgs/Image`'s fields (its header skipped: its stamp is the recording's clock).
fn raw_image<'a>(cdr: &mut Cdr<'a>) -> Parsed<RawImage<'a>> {
    cdr.header()?;
    let (height, width) = (cdr.u32()?, cdr.u32()?);
    let encoding = cdr.string()?;
    let big_endian = cdr.u8()? != 0;
    let step = cdr.u32()? as usize;
    Ok(RawImage {
        width,
        height,
        encoding,
        big_endian,
        step,
        pixels: cdr.bytes()?,
    })
}

/// A frame's `…/image/metadata`: its timestamp (ms) and time domain.
fn frame_metadata(text: &str) -> Parsed<(f64, Option<TimeDomain>)> {
    let fields = key_values(text);
    let timestamp = value(&fields, "timestamp")?;
    let stamp_ms = timestamp
        .parse()
        .map_err(|_| format!("timestamp {timestamp:?} is not a number"))?;
    let domain = match fields.iter().find(|(k, _)| *k == "timestamp_domain") {
        Some((_, d)) => Some(
            TimeDomain::parse(d)
                .ok_or_else(|| format!("timestamp_domain {d:?} is not a known one"))?,
        ),
        None => None,
    };
    Ok((stamp_ms, domain))
}

/// A stream's `camera_info` string: size and K.
fn pinhole(text: &str) -> Parsed<Pinhole> {
    let fields = key_values(text);
    let number = |key: &str| -> Parsed<f64> {
        let v = value(&fields, key)?;
        v.parse()
            .map_err(|_| format!("{key}={v:?} is not a number"))
    };
    let size = |key: &str| -> Parsed<u32> {
        let v = value(&fields, key)?;
        v.parse().map_err(|_| format!("{key}={v:?} is not a size"))
    };
    Ok(Pinhole {
        width: size("width")?,
        height: size("height")?,
        fx: number("fx")?,
        fy: number("fy")?,
        cx: number("ppx")?,
        cy: number("ppy")?,
    })
}

/// Gives each stream's images the timestamps of its metadata messages, in order, and the
/// stream its time domain.
fn stamp(streams: &mut Streams, metadata: [Vec<(f64, Option<TimeDomain>)>; 2]) -> Parsed<()> {
    let [colour, depth] = metadata;
    for (kind, meta) in [(StreamKind::Colour, colour), (StreamKind::Depth, depth)] {
        let stamps: Vec<&mut f64> = match kind {
            StreamKind::Colour => streams.colour.iter_mut().map(|(t, _)| t).collect(),
            StreamKind::Depth => streams.depth.iter_mut().map(|(t, _)| t).collect(),
        };
        if stamps.len() != meta.len() {
            return Err(format!(
                "{} {} images but {} metadata messages (…/image/metadata): their timestamps cannot be paired",
                stamps.len(),
                kind.name(),
                meta.len()
            ));
        }
        for (t, (stamp_ms, _)) in stamps.into_iter().zip(&meta) {
            *t = *stamp_ms;
        }
        if let Some(domain) = meta.iter().rev().find_map(|(_, d)| *d) {
            streams.info_mut(kind).domain = Some(domain);
        }
    }
    Ok(())
}

/// librealsense's `key=value;key=value;…`.
fn key_values(text: &str) -> Vec<(&str, &str)> {
    text.split(';')
        .filter_map(|kv| kv.split_once('='))
        .map(|(k, v)| (k.trim(), v.trim()))
        .collect()
}

/// The value of `key`.
fn value<'a>(fields: &[(&str, &'a str)], key: &str) -> Parsed<&'a str> {
    fields
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, v)| *v)
        .ok_or_else(|| format!("no {key}="))
}

/// `rotation=r0,…,r8;translation=x,y,z`: the rotation column-major, as `rs2_extrinsics`.
fn extrinsic(text: &str) -> Parsed<Isometry3<f64>> {
    let fields = key_values(text);
    let numbers = |key: &str, n: usize| -> Parsed<Vec<f64>> {
        let v: Vec<f64> = value(&fields, key)?
            .split(',')
            .map(|x| {
                x.trim()
                    .parse()
                    .map_err(|_| format!("{key}: {x:?} is not a number"))
            })
            .collect::<Parsed<_>>()?;
        let len = v.len();
        (len == n)
            .then_some(v)
            .ok_or_else(|| format!("{key} holds {len} numbers, not {n}"))
    };
    let (r, t) = (numbers("rotation", 9)?, numbers("translation", 3)?);
    let rotation = Rotation3::from_matrix(&Matrix3::from_column_slice(&r));
    Ok(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_extrinsic_reads_its_rotation_column_major() {
        // Rz(90°): column-major [0, 1, 0, -1, 0, 0, 0, 0, 1] maps x onto y.
        let e = extrinsic("rotation=0,1,0,-1,0,0,0,0,1;translation=0.01,0.02,0.03").unwrap();
        let p = e * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!(
            (p - nalgebra::Point3::new(0.01, 1.02, 0.03)).norm() < 1e-9,
            "{p}"
        );
        assert!(extrinsic("rotation=1,0,0;translation=0,0,0").is_err());
    }
}
