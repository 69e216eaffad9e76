//! The RealSense through librealsense (cargo feature `realsense`, `realsense-rust`): a live
//! camera, or a recording (`.bag`, `.db3`) played by librealsense itself, every frame of it at
//! the reader's pace ([`playback`]) — one code path but for where the frames come from. Colour
//! and depth, depth aligned to colour by librealsense's align block, intrinsics from the colour
//! stream's profile and the depth units from the depth sensor. Every frame keeps its timestamp
//! and time domain. A live frame's exposure is its own timestamp in librealsense's global time
//! domain (the camera's clock converted to the host's system clock by librealsense's
//! measurements) mapped onto `CLOCK_MONOTONIC` by [`SystemToMonotonic`]'s; a played frame is
//! exposed as long after the first as it was recorded. A recording's end is the source's end.

use std::collections::HashSet;
use std::path::Path;
use std::time::Duration;

use image::{ImageBuffer, Luma, RgbImage};
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::clock::SystemToMonotonic;
use osil_shared::frame::{DepthImage, RgbdFrame};
use osil_shared::frame_source::{CameraTime, CaptureError, FrameSource, TimeDomain, TimedFrame};
use osil_shared::ipc::RobotState;
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, FrameEx, PixelKind};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};
use realsense_rust::processing_blocks::align::Align;

use super::replayed_time::ReplayedTime;
use playback::Playback;

mod playback;

/// How long a frame may take to arrive; a recording that sends none for this long has ended.
const FRAME_TIMEOUT: Duration = Duration::from_secs(1);
/// How many framesets repeating one already taken a playback may send in a row (librealsense's
/// pipeline re-sends a stream's last frame to complete a set).
const MAX_REPEATS: usize = 64;

/// A librealsense failure, as the camera's error.
fn rs(e: impl std::fmt::Display) -> CaptureError {
    device(format!("librealsense: {e}"))
}

fn device(problem: String) -> CaptureError {
    CaptureError::Device {
        source_name: "realsense".into(),
        problem,
    }
}

/// Where the frames come from, and so how their exposure is put on the session's clock.
enum Feed {
    /// A camera streaming now.
    Live {
        pipeline: ActivePipeline,
        clock: SystemToMonotonic,
        frame_period_ns: u64,
    },
    /// A recording librealsense plays, at the reader's pace.
    Playback {
        playback: Playback,
        time: ReplayedTime,
    },
}

impl Feed {
    /// The next frameset; `None` at a recording's end (none for [`FRAME_TIMEOUT`]).
    fn wait(&mut self) -> Result<Option<CompositeFrame>, CaptureError> {
        match self {
            Feed::Live { pipeline, .. } => pipeline.wait(Some(FRAME_TIMEOUT)).map(Some).map_err(rs),
            Feed::Playback { playback, .. } => playback.wait(FRAME_TIMEOUT).map_err(rs),
        }
    }
}

/// A colour frame with the depth aligned to it.
type Pair = (ColorFrame, DepthFrame);

/// A RealSense (live or played back) giving colour and aligned depth.
pub struct RealSenseSource {
    align: Align,
    camera: CameraIntrinsics,
    t_ee_cam: Isometry3<f64>,
    name: String,
    feed: Feed,
    /// The first pair, read at opening for the intrinsics and given as the first frame.
    first: Option<Pair>,
    /// The colour frame number last given (a playback repeats frames to complete sets).
    last_frame: Option<u64>,
}

impl RealSenseSource {
    /// Starts the first RealSense found at `width`×`height` and `fps` (colour RGB8, depth Z16),
    /// mounted at `t_ee_cam` on the hand.
    pub fn open(
        width: usize,
        height: usize,
        fps: usize,
        t_ee_cam: Isometry3<f64>,
    ) -> Result<Self, CaptureError> {
        let context = Context::new().map_err(rs)?;
        if context.query_devices(HashSet::new()).is_empty() {
            return Err(device("no RealSense camera is connected".into()));
        }
        let mut config = Config::new();
        for (kind, format) in [
            (Rs2StreamKind::Depth, Rs2Format::Z16),
            (Rs2StreamKind::Color, Rs2Format::Rgb8),
        ] {
            config
                .enable_stream(kind, None, width, height, format, fps)
                .map_err(rs)?;
        }
        let feed = Feed::Live {
            pipeline: InactivePipeline::try_from(&context)
                .map_err(rs)?
                .start(Some(config))
                .map_err(rs)?,
            clock: SystemToMonotonic::new(),
            frame_period_ns: 1_000_000_000 / fps.max(1) as u64,
        };
        let name = format!("realsense {width}×{height} at {fps} fps");
        Self::start(feed, name, t_ee_cam)
    }

    /// Plays the recording at `path` (every stream it holds, once), as mounted at `t_ee_cam`.
    /// A recording librealsense refuses, or one without colour, depth or depth units, is an
    /// error naming the file.
    pub fn play(path: &Path, t_ee_cam: Isometry3<f64>) -> Result<Self, CaptureError> {
        let played = || {
            let feed = Feed::Playback {
                playback: Playback::open(path).map_err(rs)?,
                time: ReplayedTime::default(),
            };
            let name = format!("realsense playback of {}", path.display());
            Self::start(feed, name, t_ee_cam)
        };
        played().map_err(|e| device(format!("{}: {e}", path.display())))
    }

    /// The source on `feed`, its intrinsics from the first pair (kept as the first frame).
    fn start(feed: Feed, name: String, t_ee_cam: Isometry3<f64>) -> Result<Self, CaptureError> {
        let mut source = Self {
            align: Align::new(Rs2StreamKind::Color, 10).map_err(rs)?,
            camera: CameraIntrinsics::d435_640x480(),
            t_ee_cam,
            name: name.clone(),
            feed,
            first: None,
            last_frame: None,
        };
        let first = source
            .next_pair()?
            .ok_or_else(|| device(format!("{name}: no colour and depth frame came")))?;
        source.camera = intrinsics_of(&first.0, &first.1)?;
        source.first = Some(first);
        Ok(source)
    }

    /// The next colour frame not given yet and the depth aligned to it; `None` at a
    /// recording's end.
    fn next_pair(&mut self) -> Result<Option<Pair>, CaptureError> {
        for _ in 0..MAX_REPEATS {
            let Some(frames) = self.feed.wait()? else {
                return Ok(None);
            };
            self.align.queue(frames).map_err(rs)?;
            let aligned = self.align.wait(FRAME_TIMEOUT).map_err(rs)?;
            let colour = aligned.frames_of_type::<ColorFrame>().into_iter().next();
            let depth = aligned.frames_of_type::<DepthFrame>().into_iter().next();
            let (colour, depth) = colour
                .zip(depth)
                .ok_or_else(|| device("the camera sent no colour and depth pair".into()))?;
            let number = colour.frame_number();
            if self.last_frame.is_some_and(|last| number <= last) {
                continue;
            }
            self.last_frame = Some(number);
            return Ok(Some((colour, depth)));
        }
        Err(device(format!(
            "{MAX_REPEATS} framesets in a row repeat frame {:?}",
            self.last_frame
        )))
    }

    /// The colour frame's exposure on the session's clock.
    fn exposure_ns(&mut self, time: &CameraTime, now_ns: u64) -> Result<u64, CaptureError> {
        let stamp_ns = (time.timestamp_ms * 1e6).round() as i128;
        match (&mut self.feed, time.domain) {
            (Feed::Playback { time: replayed, .. }, _) => {
                Ok(replayed.exposure_ns(time.timestamp_ms / 1e3, now_ns))
            }
            (Feed::Live { clock, .. }, TimeDomain::GlobalTime) => Ok(clock.to_monotonic(stamp_ns)),
            // The host's time at the frame's arrival (no metadata from the driver): the
            // exposure was about a frame's readout before.
            (
                Feed::Live {
                    clock,
                    frame_period_ns,
                    ..
                },
                TimeDomain::SystemTime,
            ) => Ok(clock
                .to_monotonic(stamp_ns)
                .saturating_sub(*frame_period_ns)),
            (Feed::Live { .. }, TimeDomain::HardwareClock) => Err(device(
                "frames carry only the camera's own clock (hardware time domain), which cannot be \
                 paired with the arm's pose: enable global time (RS2_OPTION_GLOBAL_TIME_ENABLED)"
                    .into(),
            )),
        }
    }

    /// The system clock's offset from `CLOCK_MONOTONIC` as measured (ns), its uncertainty (ns)
    /// and drift (ns per s), for a live camera.
    pub fn clock_offset(&self) -> Option<(i128, u64, f64)> {
        match &self.feed {
            Feed::Live { clock, .. } => clock.offset(),
            Feed::Playback { .. } => None,
        }
    }
}

/// A frame's timestamp and domain as librealsense gives them.
fn camera_time(colour: &ColorFrame) -> CameraTime {
    CameraTime {
        timestamp_ms: colour.timestamp(),
        domain: match colour.timestamp_domain() {
            Rs2TimestampDomain::HardwareClock => TimeDomain::HardwareClock,
            Rs2TimestampDomain::SystemTime => TimeDomain::SystemTime,
            Rs2TimestampDomain::GlobalTime => TimeDomain::GlobalTime,
        },
    }
}

/// The colour stream's intrinsics with the depth sensor's units.
fn intrinsics_of(
    colour: &ColorFrame,
    depth: &DepthFrame,
) -> Result<CameraIntrinsics, CaptureError> {
    let intrinsics = colour.stream_profile().intrinsics().map_err(rs)?;
    let units = depth
        .depth_units()
        .map_err(|e| device(format!("no depth units (the depth sensor's option): {e}")))?;
    Ok(CameraIntrinsics {
        width: intrinsics.width() as u32,
        height: intrinsics.height() as u32,
        fx: f64::from(intrinsics.fx()),
        fy: f64::from(intrinsics.fy()),
        cx: f64::from(intrinsics.ppx()),
        cy: f64::from(intrinsics.ppy()),
        // The f32's shortest decimal (0.001, not 0.0010000000475).
        depth_scale: units
            .to_string()
            .parse()
            .map_err(|e| device(format!("depth units: {e}")))?,
    })
}

impl FrameSource for RealSenseSource {
    fn describe(&self) -> String {
        self.name.clone()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let pair = match self.first.take() {
            Some(pair) => pair,
            None => match self.next_pair()? {
                Some(pair) => pair,
                None => return Ok(None),
            },
        };
        let (colour, depth) = pair;
        let time = camera_time(&colour);
        let exposure_ns = self.exposure_ns(&time, state.time_ns)?;
        let (w, h) = (colour.width() as u32, colour.height() as u32);
        let mut color = RgbImage::new(w, h);
        for (p, px) in colour.iter().zip(color.pixels_mut()) {
            px.0 = match p {
                PixelKind::Rgb8 { r, g, b } => [*r, *g, *b],
                PixelKind::Bgr8 { b, g, r } => [*r, *g, *b],
                _ => return Err(device("the colour stream is not RGB8".into())),
            };
        }
        let mut aligned: DepthImage = ImageBuffer::from_pixel(w, h, Luma([0u16]));
        for (p, px) in depth.iter().zip(aligned.pixels_mut()) {
            if let PixelKind::Z16 { depth } = p {
                px.0 = [*depth];
            }
        }
        Ok(Some(TimedFrame {
            frame: RgbdFrame {
                color,
                depth: aligned,
            },
            exposure_ns,
            camera_time: Some(time),
        }))
    }
}
