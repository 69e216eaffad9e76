//! RealSense recordings read in pure Rust, in both formats librealsense writes: ROS 1 `.bag`
//! (`ros1`, up to 2.57) and ROS 2 `.db3` (`db3`, rosbag2's SQLite storage, from 2.58),
//! told apart by their first bytes. Each colour frame is paired with the depth frame nearest
//! in time and that depth aligned to it ([`align`]), so the frames are in the demo format's
//! colour-aligned convention, in the recording's own depth units. Each frame keeps the
//! timestamp and time domain librealsense recorded.
//!
//! A recording without colour, depth, depth units, intrinsics or the depth-to-colour
//! extrinsic is refused, naming what is missing: nothing is guessed.

pub mod align;
mod cdr;
mod db3;
mod le_reader;
mod pixels;
mod ros1;
mod sqlite;

use std::path::{Path, PathBuf};

use image::RgbImage;
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::file_error::FileError;
use osil_shared::frame::{DepthImage, RgbdFrame};
use osil_shared::frame_source::{CameraTime, CaptureError, FrameSource, TimeDomain, TimedFrame};
use osil_shared::ipc::RobotState;

use super::replayed_time::ReplayedTime;

/// A problem found while parsing, before it is tied to the recording's path.
type Parsed<T> = Result<T, String>;

/// The two streams a recording is read for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StreamKind {
    Colour = 0,
    Depth = 1,
}

impl StreamKind {
    /// The stream `/device_0/sensor_<s>/<Stream>_<i>/…` names, and the rest of the topic.
    fn of_topic(topic: &str) -> Option<(Self, &str)> {
        let mut parts = topic.splitn(5, '/');
        let (_, _device, _sensor, stream) =
            (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
        let kind = if stream.starts_with("Color") {
            Self::Colour
        } else if stream.starts_with("Depth") {
            Self::Depth
        } else {
            return None;
        };
        Some((kind, parts.next().unwrap_or("")))
    }

    fn name(self) -> &'static str {
        match self {
            Self::Colour => "colour",
            Self::Depth => "depth",
        }
    }
}

/// Whether `topic` holds the depth units: librealsense writes `Depth_Units`; `Depth Units`
/// is the option's own name, which other writers kept.
fn is_depth_units_topic(topic: &str) -> bool {
    topic.ends_with("/option/Depth_Units/value") || topic.ends_with("/option/Depth Units/value")
}

/// A stream's pinhole camera as recorded (no depth units yet).
#[derive(Debug, Clone, Copy)]
struct Pinhole {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

/// What a recording says about one stream, besides its images.
#[derive(Debug, Default)]
struct StreamInfo {
    pinhole: Option<Pinhole>,
    /// The map from the reference stream into this one (`p_this = T · p_ref`).
    from_reference: Option<Isometry3<f64>>,
    domain: Option<TimeDomain>,
}

/// What a reader found in a recording, unchecked: each stream's images with their timestamps
/// (ms), what the recording says of each stream, the depth units.
#[derive(Default)]
struct Streams {
    colour: Vec<(f64, RgbImage)>,
    depth: Vec<(f64, DepthImage)>,
    info: [StreamInfo; 2],
    depth_units: Option<f64>,
}

impl Streams {
    /// Keeps an image of stream `kind` stamped `stamp_ms`, decoded by `colour` or `depth`
    /// as the stream is.
    fn push_image(
        &mut self,
        kind: StreamKind,
        stamp_ms: f64,
        colour: impl FnOnce() -> Parsed<RgbImage>,
        depth: impl FnOnce() -> Parsed<DepthImage>,
    ) -> Parsed<()> {
        match kind {
            StreamKind::Colour => self.colour.push((stamp_ms, colour()?)),
            StreamKind::Depth => self.depth.push((stamp_ms, depth()?)),
        }
        Ok(())
    }

    fn info_mut(&mut self, kind: StreamKind) -> &mut StreamInfo {
        &mut self.info[kind as usize]
    }

    /// `kind`'s intrinsics, refused if it has none or no camera could have them.
    fn intrinsics(&self, kind: StreamKind, depth_scale: f64) -> Parsed<CameraIntrinsics> {
        let Some(p) = self.info[kind as usize].pinhole else {
            return Err(format!("no {} camera_info", kind.name()));
        };
        let camera = CameraIntrinsics {
            width: p.width,
            height: p.height,
            fx: p.fx,
            fy: p.fy,
            cx: p.cx,
            cy: p.cy,
            depth_scale,
        };
        camera
            .check()
            .map_err(|e| format!("{} camera_info: {} {}", kind.name(), e.field, e.problem))?;
        Ok(camera)
    }

    /// The depth-to-colour extrinsic, `T_c · T_d⁻¹` from each stream's map from the reference.
    fn depth_to_colour(&self) -> Parsed<Isometry3<f64>> {
        let of = |kind: StreamKind| {
            self.info[kind as usize].from_reference.ok_or_else(|| {
                format!(
                    "no extrinsic for the {} stream (…/tf/…): depth cannot be aligned to colour",
                    kind.name()
                )
            })
        };
        Ok(of(StreamKind::Colour)? * of(StreamKind::Depth)?.inverse())
    }
}

/// A recorded frame: colour with the depth aligned to it, and the colour frame's timestamp.
#[derive(Debug, Clone)]
pub struct RecordedFrame {
    /// The colour frame's timestamp and time domain, as librealsense recorded them.
    pub time: CameraTime,
    /// Colour and aligned depth.
    pub frame: RgbdFrame,
}

/// A RealSense recording's colour frames, each with the nearest depth frame aligned to it.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The colour camera (depth in the recording's depth units).
    pub camera: CameraIntrinsics,
    /// The depth-to-colour extrinsic (`p_colour = T · p_depth`).
    pub depth_to_colour: Isometry3<f64>,
    /// Frames in time order.
    pub frames: Vec<RecordedFrame>,
}

/// The two formats.
enum Format {
    Ros1,
    Db3,
}

/// The format of the file at `path`, from its first bytes.
fn format_of(path: &Path) -> Parsed<Format> {
    use std::io::Read;
    let mut head = [0u8; 16];
    let n = std::fs::File::open(path)
        .and_then(|f| f.take(16).read(&mut head))
        .map_err(|e| format!("cannot read: {e}"))?;
    match &head[..n] {
        h if h.starts_with(b"#ROSBAG V2.0") => Ok(Format::Ros1),
        h if h.starts_with(b"SQLite format 3\0") => Ok(Format::Db3),
        _ => Err(
            "neither a ROS 1 bag (#ROSBAG V2.0) nor a ROS 2 .db3 (SQLite): not a RealSense recording"
                .into(),
        ),
    }
}

impl Recording {
    /// Reads the recording at `path` (`.bag` or `.db3`, whatever its name).
    pub fn open(path: &Path) -> Result<Self, FileError> {
        let streams = match format_of(path) {
            Ok(Format::Ros1) => ros1::read(path),
            Ok(Format::Db3) => db3::read(path),
            Err(e) => Err(e),
        };
        streams
            .and_then(Self::from_streams)
            .map_err(|problem| FileError::new(path, problem))
    }

    fn from_streams(mut s: Streams) -> Parsed<Self> {
        if s.colour.is_empty() {
            return Err("no colour images (…/Color_*/image/data)".into());
        }
        if s.depth.is_empty() {
            return Err("no depth images (…/Depth_*/image/data)".into());
        }
        let units = s.depth_units.ok_or(
            "no depth units (…/option/Depth_Units/value): its depth cannot be read in metres",
        )?;
        if !(units.is_finite() && units > 0.0) {
            return Err(format!("depth units {units} are not positive"));
        }
        let camera = s.intrinsics(StreamKind::Colour, units)?;
        let depth_camera = s.intrinsics(StreamKind::Depth, units)?;
        let depth_to_colour = s.depth_to_colour()?;
        let colour_sizes: Vec<_> = s.colour.iter().map(|(_, i)| i.dimensions()).collect();
        check_sizes(StreamKind::Colour, &colour_sizes, &camera)?;
        let depth_sizes: Vec<_> = s.depth.iter().map(|(_, i)| i.dimensions()).collect();
        check_sizes(StreamKind::Depth, &depth_sizes, &depth_camera)?;
        s.colour.sort_by(|a, b| a.0.total_cmp(&b.0));
        s.depth.sort_by(|a, b| a.0.total_cmp(&b.0));
        let domain = s.info[StreamKind::Colour as usize]
            .domain
            .unwrap_or(TimeDomain::HardwareClock);
        let frames = s
            .colour
            .into_iter()
            .map(|(stamp_ms, color)| {
                let (_, depth) = s
                    .depth
                    .iter()
                    .min_by(|a, b| (a.0 - stamp_ms).abs().total_cmp(&(b.0 - stamp_ms).abs()))
                    .expect("depth is not empty");
                let depth = align::align_to_colour(depth, &depth_camera, &camera, &depth_to_colour);
                RecordedFrame {
                    time: CameraTime {
                        timestamp_ms: stamp_ms,
                        domain,
                    },
                    frame: RgbdFrame { color, depth },
                }
            })
            .collect();
        Ok(Self {
            camera,
            depth_to_colour,
            frames,
        })
    }
}

/// Every image of stream `kind` (their `sizes`) must be its camera_info's size.
fn check_sizes(kind: StreamKind, sizes: &[(u32, u32)], camera: &CameraIntrinsics) -> Parsed<()> {
    if sizes.iter().all(|&s| s == (camera.width, camera.height)) {
        Ok(())
    } else {
        Err(format!(
            "{} images are not all {}×{}, their camera_info's size",
            kind.name(),
            camera.width,
            camera.height
        ))
    }
}

/// The frames of a RealSense recording, in order, on a hand-eye calibration given beside it,
/// exposed as far apart as they were recorded.
pub struct RecordingSource {
    path: PathBuf,
    recording: Recording,
    t_ee_cam: Isometry3<f64>,
    next: usize,
    time: ReplayedTime,
}

impl RecordingSource {
    /// Reads `path` (the whole recording); the camera sits at `t_ee_cam` on the hand.
    pub fn open(path: &Path, t_ee_cam: Isometry3<f64>) -> Result<Self, FileError> {
        Ok(Self {
            path: path.to_path_buf(),
            recording: Recording::open(path)?,
            t_ee_cam,
            next: 0,
            time: ReplayedTime::default(),
        })
    }
}

impl FrameSource for RecordingSource {
    fn describe(&self) -> String {
        format!("realsense recording {}", self.path.display())
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.recording.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let Some(recorded) = self.recording.frames.get(self.next) else {
            return Ok(None);
        };
        self.next += 1;
        Ok(Some(TimedFrame {
            frame: recorded.frame.clone(),
            exposure_ns: self
                .time
                .exposure_ns(recorded.time.timestamp_ms / 1e3, state.time_ns),
            camera_time: Some(recorded.time),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_named_by_their_topics() {
        assert_eq!(
            StreamKind::of_topic("/device_0/sensor_1/Color_0/image/data"),
            Some((StreamKind::Colour, "image/data"))
        );
        assert_eq!(
            StreamKind::of_topic("/device_0/sensor_0/Depth_0/tf/ref_1"),
            Some((StreamKind::Depth, "tf/ref_1"))
        );
        assert_eq!(StreamKind::of_topic("/device_0/sensor_0/info"), None);
        assert_eq!(StreamKind::of_topic("/file_version"), None);
    }
}
