//! ROS 1 `.bag` recordings as librealsense up to 2.57 writes them (the `rosbag` crate reads the
//! chunks, lz4 or none): `…/<Stream>_<i>/image/data` as `sensor_msgs/Image` (its stamp the
//! frame's timestamp), `…/image/metadata` as `diagnostic_msgs/KeyValue` (the time domain),
//! `…/info/camera_info` as `sensor_msgs/CameraInfo`, `…/tf/<ref>` as `geometry_msgs/Transform`
//! (reference stream → this one), the depth units as `std_msgs/Float32` on
//! `…/option/Depth_Units/value` (librealsense's spelling; older writers used a space).

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use osil_shared::frame_source::TimeDomain;
use rosbag::{ChunkRecord, MessageRecord, RosBag};

use super::le_reader::LeReader;
use super::pixels::{colour_from_raw, depth_from_raw, RawImage};
use super::{Parsed, Pinhole, StreamKind, Streams};

/// A ROS 1 `string`.
fn string(f: &mut LeReader<'_>) -> Parsed<String> {
    Ok(String::from_utf8_lossy(f.counted()?).into_owned())
}

/// A `std_msgs/Header`; returns its stamp (ns).
fn header(f: &mut LeReader<'_>) -> Parsed<u64> {
    let _seq = f.u32()?;
    let (sec, nsec) = (f.u32()?, f.u32()?);
    let _frame = string(f)?;
    Ok(u64::from(sec) * 1_000_000_000 + u64::from(nsec))
}

/// A `sensor_msgs/Image`: its stamp (ns) and pixels (librealsense appends a float, the
/// frame's depth units, which is not read: the sensor option is the recording's units).
fn image(data: &[u8]) -> Parsed<(u64, RawImage<'_>)> {
    let mut f = LeReader::new(data, 0);
    let stamp_ns = header(&mut f)?;
    let (height, width) = (f.u32()?, f.u32()?);
    let encoding = string(&mut f)?;
    let big_endian = f.take(1)?[0] != 0;
    let step = f.u32()? as usize;
    let pixels = f.counted()?;
    Ok((
        stamp_ns,
        RawImage {
            width,
            height,
            encoding,
            big_endian,
            step,
            pixels,
        },
    ))
}

/// `sensor_msgs/CameraInfo`: size and K.
fn camera_info(data: &[u8]) -> Parsed<Pinhole> {
    let mut f = LeReader::new(data, 0);
    header(&mut f)?;
    let (height, width) = (f.u32()?, f.u32()?);
    let _model = string(&mut f)?;
    let n = f.u32()? as usize;
    for _ in 0..n {
        f.f64()?;
    }
    let mut k = [0.0; 9];
    for v in &mut k {
        *v = f.f64()?;
    }
    Ok(Pinhole {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
    })
}

/// `geometry_msgs/Transform` as an isometry.
fn transform(data: &[u8]) -> Parsed<Isometry3<f64>> {
    let mut f = LeReader::new(data, 0);
    let t = Translation3::new(f.f64()?, f.f64()?, f.f64()?);
    let (x, y, z, w) = (f.f64()?, f.f64()?, f.f64()?, f.f64()?);
    Ok(Isometry3::from_parts(
        t,
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    ))
}

/// The streams of the bag at `path`.
pub fn read(path: &Path) -> Parsed<Streams> {
    check_index_position(path)?;
    // The rosbag crate indexes its records unchecked: a corrupt record panics in it. The
    // common corruption, a file cut short, is refused above; this catches the rest.
    std::panic::catch_unwind(|| read_bag(path))
        .unwrap_or_else(|_| Err("its records are corrupt (the rosbag reader gave up)".into()))
}

fn read_bag(path: &Path) -> Parsed<Streams> {
    let bag = RosBag::new(path).map_err(|e| format!("not a ROS1 bag: {e}"))?;
    let mut topics = std::collections::HashMap::new();
    let mut streams = Streams::default();
    for record in bag.chunk_records() {
        let ChunkRecord::Chunk(chunk) =
            record.map_err(|e| format!("a chunk does not read: {e}"))?
        else {
            continue;
        };
        for message in chunk.messages() {
            match message.map_err(|e| format!("a message does not read: {e}"))? {
                MessageRecord::Connection(c) => {
                    topics.insert(c.id, c.topic.to_string());
                }
                MessageRecord::MessageData(m) => {
                    if let Some(topic) = topics.get(&m.conn_id) {
                        take(&mut streams, topic, m.data)
                            .map_err(|e| format!("topic {topic}: {e}"))?;
                    }
                }
            }
        }
    }
    // The index librealsense writes last: a recording cut inside it has every chunk but was
    // not finished.
    for record in bag.index_records() {
        record.map_err(|e| format!("cut short: its index, written last, does not read ({e})"))?;
    }
    Ok(streams)
}

/// Keeps the message `data` of `topic` if it is one the recording needs.
fn take(streams: &mut Streams, topic: &str, data: &[u8]) -> Parsed<()> {
    let Some((kind, rest)) = StreamKind::of_topic(topic) else {
        if super::is_depth_units_topic(topic) {
            // The f32's shortest decimal (0.001, not 0.0010000000475).
            let f = LeReader::new(data, 0).f32()?;
            streams.depth_units = Some(f.to_string().parse().unwrap_or(f64::from(f)));
        }
        return Ok(());
    };
    match rest {
        "image/data" => {
            let (stamp_ns, raw) = image(data)?;
            streams.push_image(
                kind,
                stamp_ns as f64 / 1e6,
                || colour_from_raw(&raw),
                || depth_from_raw(&raw),
            )?;
        }
        "image/metadata" => {
            let mut f = LeReader::new(data, 0);
            let (key, value) = (string(&mut f)?, string(&mut f)?);
            if key == "timestamp_domain" {
                streams.info_mut(kind).domain = Some(
                    TimeDomain::parse(&value)
                        .ok_or_else(|| format!("timestamp_domain {value:?} is not a known one"))?,
                );
            }
        }
        "info/camera_info" => streams.info_mut(kind).pinhole = Some(camera_info(data)?),
        tf if tf.starts_with("tf/") => {
            streams.info_mut(kind).from_reference = Some(transform(data)?);
        }
        _ => {}
    }
    Ok(())
}

/// The bag header's `index_pos` (where the index section starts) must lie inside the file:
/// a recording cut short mid-write points past its end.
fn check_index_position(path: &Path) -> Parsed<()> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read: {e}"))?;
    let len = file
        .metadata()
        .map_err(|e| format!("cannot read: {e}"))?
        .len();
    let mut head = Vec::with_capacity(4096);
    file.take(4096)
        .read_to_end(&mut head)
        .map_err(|e| format!("cannot read: {e}"))?;
    const FIELD: &[u8] = b"index_pos=";
    let Some(at) = head.windows(FIELD.len()).position(|w| w == FIELD) else {
        return Err("not a ROS1 bag: no index_pos in its header".into());
    };
    let bytes = head
        .get(at + FIELD.len()..at + FIELD.len() + 8)
        .ok_or("not a ROS1 bag: its header is cut off")?;
    let index_pos = u64::from_le_bytes(bytes.try_into().expect("8 bytes"));
    if index_pos > len {
        return Err(format!(
            "cut short: its index starts at byte {index_pos} but the file has {len} (was the recording interrupted?)"
        ));
    }
    Ok(())
}
