//! RealSense recordings (`.bag`) in pure Rust: ROS1 bags with lz4 chunks as librealsense
//! writes them (`/device_0/sensor_<s>/<Stream>_<i>/image/data` as `sensor_msgs/Image`, their
//! `info/camera_info`, each stream's extrinsics from the reference stream as `tf/<ref>`
//! (`geometry_msgs/Transform`, the map reference → stream), the depth units as
//! `/device_0/sensor_0/option/Depth Units/value`). Depth is aligned to colour here (each depth
//! pixel's footprint projected into the colour image, nearest surface kept), so the frames are
//! in the demo format's colour-aligned convention. Lens distortion is not modelled: D400 depth
//! has none and its colour stream's is close to zero.

use std::collections::HashMap;
use std::path::Path;

use image::{ImageBuffer, Luma, RgbImage};
use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::file_error::FileError;
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;
use rosbag::{ChunkRecord, MessageRecord, RosBag};

use super::replayed_time::ReplayedTime;

use osil_shared::frame::{DepthImage, RgbdFrame};

/// A problem found while parsing, before it is tied to the bag's path.
type Parsed<T> = Result<T, String>;

/// `Ok` when `holds`, else the problem `why` describes.
fn ensure(holds: bool, why: impl FnOnce() -> String) -> Parsed<()> {
    if holds {
        Ok(())
    } else {
        Err(why())
    }
}

/// The depth units librealsense uses unless the bag says otherwise (m).
const DEFAULT_DEPTH_UNITS_M: f64 = 0.001;

/// A reader of ROS1-serialised fields (little endian).
struct Fields<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    fn take(&mut self, n: usize) -> Parsed<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let end = end.ok_or_else(|| format!("message cut off at byte {}", self.at))?;
        let bytes = &self.data[self.at..end];
        self.at = end;
        Ok(bytes)
    }

    fn u32(&mut self) -> Parsed<u32> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("take gives 4 bytes"),
        ))
    }

    fn f32(&mut self) -> Parsed<f32> {
        Ok(f32::from_le_bytes(
            self.take(4)?.try_into().expect("take gives 4 bytes"),
        ))
    }

    fn f64(&mut self) -> Parsed<f64> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("take gives 8 bytes"),
        ))
    }

    fn string(&mut self) -> Parsed<String> {
        let n = self.u32()? as usize;
        Ok(String::from_utf8_lossy(self.take(n)?).into_owned())
    }

    fn bytes(&mut self) -> Parsed<&'a [u8]> {
        let n = self.u32()? as usize;
        self.take(n)
    }

    /// `std_msgs/Header`; returns its stamp (ns).
    fn header(&mut self) -> Parsed<u64> {
        let _seq = self.u32()?;
        let (sec, nsec) = (self.u32()?, self.u32()?);
        let _frame = self.string()?;
        Ok(u64::from(sec) * 1_000_000_000 + u64::from(nsec))
    }
}

/// A decoded `sensor_msgs/Image`.
struct ImageMsg {
    stamp_ns: u64,
    width: u32,
    height: u32,
    encoding: String,
    data: Vec<u8>,
}

fn image(data: &[u8]) -> Parsed<ImageMsg> {
    let mut f = Fields::new(data);
    let stamp_ns = f.header()?;
    let (height, width) = (f.u32()?, f.u32()?);
    let encoding = f.string()?;
    let big_endian = f.take(1)?[0] != 0;
    let step = f.u32()? as usize;
    let pixels = f.bytes()?;
    let bpp = match encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "mono16" | "16UC1" | "z16" => 2,
        other => {
            return Err(format!(
                "image encoding {other:?} is not read (rgb8, bgr8, rgba8, bgra8, mono16, 16UC1)"
            ))
        }
    };
    if big_endian && bpp == 2 {
        return Err("big-endian depth is not read".into());
    }
    let row = width as usize * bpp;
    if step < row || pixels.len() < step * height as usize {
        return Err(format!(
            "{width}×{height} {encoding} image with step {step} holds only {} bytes",
            pixels.len()
        ));
    }
    let mut out = Vec::with_capacity(row * height as usize);
    for r in 0..height as usize {
        out.extend_from_slice(&pixels[r * step..r * step + row]);
    }
    Ok(ImageMsg {
        stamp_ns,
        width,
        height,
        encoding,
        data: out,
    })
}

/// `sensor_msgs/CameraInfo`: size and K.
fn camera_info(data: &[u8]) -> Parsed<(u32, u32, [f64; 9])> {
    let mut f = Fields::new(data);
    f.header()?;
    let (height, width) = (f.u32()?, f.u32()?);
    let _model = f.string()?;
    let n = f.u32()? as usize;
    for _ in 0..n {
        f.f64()?;
    }
    let mut k = [0.0; 9];
    for v in &mut k {
        *v = f.f64()?;
    }
    Ok((width, height, k))
}

/// `geometry_msgs/Transform` as an isometry.
fn transform(data: &[u8]) -> Parsed<Isometry3<f64>> {
    let mut f = Fields::new(data);
    let t = Translation3::new(f.f64()?, f.f64()?, f.f64()?);
    let (x, y, z, w) = (f.f64()?, f.f64()?, f.f64()?, f.f64()?);
    Ok(Isometry3::from_parts(
        t,
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    ))
}

/// The stream part of a topic (`/device_0/sensor_1/Color_0`), if it is one of `kind`.
fn stream_of<'t>(topic: &'t str, kind: &str) -> Option<&'t str> {
    let parts: Vec<&str> = topic.splitn(5, '/').collect();
    (parts.len() >= 4 && parts[3].starts_with(kind))
        .then(|| &topic[..parts[..4].iter().map(|p| p.len() + 1).sum::<usize>() - 1])
}

/// The intrinsics of `stream`'s camera_info, refused if no camera could have them.
fn intrinsics(
    stream: &str,
    (width, height, k): (u32, u32, [f64; 9]),
    depth_scale: f64,
) -> Parsed<CameraIntrinsics> {
    let camera = CameraIntrinsics {
        width,
        height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        depth_scale,
    };
    camera
        .check()
        .map_err(|e| format!("{stream}/camera_info: {} {}", e.field, e.problem))?;
    Ok(camera)
}

/// A RealSense recording's colour frames, each with the nearest depth frame aligned to it.
pub struct BagRecording {
    /// The colour camera (depth in the bag's depth units).
    pub camera: CameraIntrinsics,
    /// Frames in time order: (stamp in s from the first, frame).
    pub frames: Vec<(f64, RgbdFrame)>,
}

/// What a bag's messages say, by kind: the images, each stream's `camera_info` and
/// extrinsics, the depth units.
struct Messages {
    colour: Vec<ImageMsg>,
    depth: Vec<ImageMsg>,
    infos: HashMap<String, (u32, u32, [f64; 9])>,
    extrinsics: HashMap<String, Isometry3<f64>>,
    units: f64,
}

impl Messages {
    /// Every message of `bag`, chunk by chunk.
    fn of(bag: &RosBag) -> Parsed<Self> {
        let mut topics: HashMap<u32, String> = HashMap::new();
        let mut messages = Self {
            colour: Vec::new(),
            depth: Vec::new(),
            infos: HashMap::new(),
            extrinsics: HashMap::new(),
            units: DEFAULT_DEPTH_UNITS_M,
        };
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
                            messages
                                .take(topic, m.data)
                                .map_err(|e| format!("topic {topic}: {e}"))?;
                        }
                    }
                }
            }
        }
        Ok(messages)
    }

    /// Keeps the message `data` of `topic` if it is one the recording needs.
    fn take(&mut self, topic: &str, data: &[u8]) -> Parsed<()> {
        if topic.ends_with("/image/data") {
            if stream_of(topic, "Color").is_some() {
                self.colour.push(image(data)?);
            } else if stream_of(topic, "Depth").is_some() {
                self.depth.push(image(data)?);
            }
        } else if topic.ends_with("/info/camera_info") {
            let stream = topic.trim_end_matches("/info/camera_info").to_string();
            self.infos.insert(stream, camera_info(data)?);
        } else if topic.contains("/tf/") {
            let stream = topic[..topic.find("/tf/").unwrap_or(0)].to_string();
            self.extrinsics.insert(stream, transform(data)?);
        } else if topic.ends_with("/option/Depth Units/value") {
            // The f32's shortest decimal (0.001, not 0.0010000000475).
            let f = Fields::new(data).f32()?;
            self.units = f.to_string().parse().unwrap_or(f64::from(f));
        }
        Ok(())
    }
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

impl BagRecording {
    /// Reads `path`.
    pub fn open(path: &Path) -> Result<Self, FileError> {
        check_index_position(path).map_err(|problem| FileError::new(path, problem))?;
        // The rosbag crate indexes its records unchecked: a corrupt record panics in it. The
        // common corruption, a file cut short, is refused above; this catches the rest.
        std::panic::catch_unwind(|| Self::read(path))
            .unwrap_or_else(|_| Err("its records are corrupt (the rosbag reader gave up)".into()))
            .map_err(|problem| FileError::new(path, problem))
    }

    fn read(path: &Path) -> Parsed<Self> {
        let bag = RosBag::new(path).map_err(|e| format!("not a ROS1 bag: {e}"))?;
        let Messages {
            mut colour,
            mut depth,
            infos,
            extrinsics,
            units,
        } = Messages::of(&bag)?;
        ensure(!colour.is_empty(), || {
            "no colour images (…/Color_*/image/data)".into()
        })?;
        ensure(!depth.is_empty(), || {
            "no depth images (…/Depth_*/image/data)".into()
        })?;
        ensure(units.is_finite() && units > 0.0, || {
            format!("depth units {units} are not positive")
        })?;
        let stream = |kind: &str| {
            infos
                .keys()
                .find(|s| stream_of(&format!("{s}/x"), kind).is_some())
                .cloned()
                .ok_or_else(|| format!("no {kind} camera_info"))
        };
        let (colour_stream, depth_stream) = (stream("Color")?, stream("Depth")?);
        let camera = intrinsics(&colour_stream, infos[&colour_stream], units)?;
        let depth_camera = intrinsics(&depth_stream, infos[&depth_stream], units)?;
        // Each stream's tf maps the reference stream into it: depth → colour is T_c · T_d⁻¹.
        let of = |s: &str| {
            extrinsics
                .get(s)
                .copied()
                .unwrap_or_else(Isometry3::identity)
        };
        let depth_to_colour = of(&colour_stream) * of(&depth_stream).inverse();
        colour.sort_by_key(|m| m.stamp_ns);
        depth.sort_by_key(|m| m.stamp_ns);
        let t0 = colour[0].stamp_ns;
        let frames = colour
            .iter()
            .map(|c| {
                let d = depth
                    .iter()
                    .min_by_key(|d| d.stamp_ns.abs_diff(c.stamp_ns))
                    .expect("depth is not empty");
                let frame = RgbdFrame {
                    color: rgb(c, &camera)?,
                    depth: align(d, &depth_camera, &camera, &depth_to_colour)?,
                };
                Ok(((c.stamp_ns - t0) as f64 * 1e-9, frame))
            })
            .collect::<Parsed<_>>()?;
        Ok(Self { camera, frames })
    }
}

/// The frames of a RealSense `.bag`, in order, on a hand-eye calibration given beside it.
pub struct BagSource {
    path: std::path::PathBuf,
    recording: BagRecording,
    t_ee_cam: Isometry3<f64>,
    next: usize,
    time: ReplayedTime,
}

impl BagSource {
    /// Reads `path` (the whole recording); the camera sits at `t_ee_cam` on the hand.
    pub fn open(path: &Path, t_ee_cam: Isometry3<f64>) -> Result<Self, FileError> {
        Ok(Self {
            path: path.to_path_buf(),
            recording: BagRecording::open(path)?,
            t_ee_cam,
            next: 0,
            time: ReplayedTime::default(),
        })
    }
}

impl FrameSource for BagSource {
    fn describe(&self) -> String {
        format!("realsense bag {}", self.path.display())
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.recording.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let Some((stamp_s, frame)) = self.recording.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        Ok(Some(TimedFrame {
            frame: frame.clone(),
            exposure_ns: self.time.exposure_ns(*stamp_s, state.time_ns),
        }))
    }
}

/// The colour image as RGB.
fn rgb(m: &ImageMsg, camera: &CameraIntrinsics) -> Parsed<RgbImage> {
    ensure((m.width, m.height) == (camera.width, camera.height), || {
        format!(
            "colour image {}×{} does not match its camera_info {}×{}",
            m.width, m.height, camera.width, camera.height
        )
    })?;
    let bpp = m.data.len() / (m.width * m.height) as usize;
    let bgr = m.encoding.starts_with("bgr");
    Ok(RgbImage::from_fn(m.width, m.height, |x, y| {
        let i = (y * m.width + x) as usize * bpp;
        let p = &m.data[i..i + 3];
        image::Rgb(if bgr {
            [p[2], p[1], p[0]]
        } else {
            [p[0], p[1], p[2]]
        })
    }))
}

/// The depth image re-projected into the colour camera: each depth pixel's footprint
/// (its corners at ±½ pixel) covers the colour pixels whose centres it lands on; the nearest
/// reading wins, and colour pixels no depth pixel reaches (behind a nearer edge) read nothing.
fn align(
    m: &ImageMsg,
    depth_camera: &CameraIntrinsics,
    camera: &CameraIntrinsics,
    depth_to_colour: &Isometry3<f64>,
) -> Parsed<DepthImage> {
    ensure(
        (m.width, m.height) == (depth_camera.width, depth_camera.height),
        || {
            format!(
                "depth image {}×{} does not match its camera_info {}×{}",
                m.width, m.height, depth_camera.width, depth_camera.height
            )
        },
    )?;
    let mut out: DepthImage = ImageBuffer::from_pixel(camera.width, camera.height, Luma([0u16]));
    for v in 0..m.height {
        for u in 0..m.width {
            let i = (v * m.width + u) as usize * 2;
            let raw = u16::from_le_bytes([m.data[i], m.data[i + 1]]);
            if raw == 0 {
                continue;
            }
            let z = f64::from(raw) * depth_camera.depth_scale;
            let corner = |du: f64, dv: f64| -> Option<(f64, f64, f64)> {
                let p = depth_camera.back_project(f64::from(u) + du, f64::from(v) + dv, z);
                let q: Point3<f64> = depth_to_colour * p;
                camera.project(&q).map(|(x, y)| (x, y, q.z))
            };
            let (Some(a), Some(b)) = (corner(-0.5, -0.5), corner(0.5, 0.5)) else {
                continue;
            };
            let reading = (((a.2 + b.2) / 2.0) / camera.depth_scale)
                .round()
                .clamp(1.0, 65535.0) as u16;
            // The colour pixels whose centres (at integer coordinates) the footprint covers.
            let (x0, x1) = (a.0.min(b.0).ceil().max(0.0), a.0.max(b.0).ceil());
            let (y0, y1) = (a.1.min(b.1).ceil().max(0.0), a.1.max(b.1).ceil());
            let mut y = y0;
            while y < y1 && y < f64::from(camera.height) {
                let mut x = x0;
                while x < x1 && x < f64::from(camera.width) {
                    let px = out.get_pixel_mut(x as u32, y as u32);
                    if px[0] == 0 || reading < px[0] {
                        px[0] = reading;
                    }
                    x += 1.0;
                }
                y += 1.0;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_names_come_from_topics() {
        assert_eq!(
            stream_of("/device_0/sensor_1/Color_0/image/data", "Color"),
            Some("/device_0/sensor_1/Color_0")
        );
        assert_eq!(
            stream_of("/device_0/sensor_1/Color_0/image/data", "Depth"),
            None
        );
    }
}
