//! The live RealSense camera (cargo feature `realsense`): colour and depth from
//! `realsense-rust`, depth aligned to colour by librealsense's own align block, intrinsics
//! from the colour stream's profile and the depth units from the depth frames. Each frame's
//! exposure is its own timestamp: in librealsense's global time domain (the camera's clock
//! converted to the host's system clock by librealsense's measurements) mapped onto
//! `CLOCK_MONOTONIC` by [`SystemToMonotonic`]'s.

use std::collections::HashSet;
use std::time::Duration;

use image::{ImageBuffer, Luma, RgbImage};
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::clock::SystemToMonotonic;
use osil_shared::frame::{DepthImage, RgbdFrame};
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, DepthFrame, FrameEx, PixelKind};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};
use realsense_rust::processing_blocks::align::Align;

/// How long a frame may take to arrive.
const FRAME_TIMEOUT: Duration = Duration::from_secs(1);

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

/// A RealSense streaming colour and aligned depth.
pub struct RealSenseSource {
    pipeline: ActivePipeline,
    align: Align,
    camera: CameraIntrinsics,
    t_ee_cam: Isometry3<f64>,
    name: String,
    clock: SystemToMonotonic,
    frame_period_ns: u64,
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
        let devices = context.query_devices(HashSet::new());
        if devices.is_empty() {
            return Err(device("no RealSense camera is connected".into()));
        }
        let mut config = Config::new();
        config
            .enable_stream(
                Rs2StreamKind::Depth,
                None,
                width,
                height,
                Rs2Format::Z16,
                fps,
            )
            .map_err(rs)?
            .enable_stream(
                Rs2StreamKind::Color,
                None,
                width,
                height,
                Rs2Format::Rgb8,
                fps,
            )
            .map_err(rs)?;
        let pipeline = InactivePipeline::try_from(&context)
            .map_err(rs)?
            .start(Some(config))
            .map_err(rs)?;
        let align = Align::new(Rs2StreamKind::Color, 10).map_err(rs)?;
        let mut source = Self {
            pipeline,
            align,
            camera: CameraIntrinsics::d435_640x480(),
            t_ee_cam,
            name: "realsense".into(),
            clock: SystemToMonotonic::new(),
            frame_period_ns: 1_000_000_000 / fps.max(1) as u64,
        };
        let (colour, depth) = source.aligned()?;
        source.camera = intrinsics_of(&colour, &depth)?;
        source.name = format!("realsense {}×{} at {fps} fps", width, height);
        Ok(source)
    }

    /// The next colour frame and the depth aligned to it.
    fn aligned(&mut self) -> Result<(ColorFrame, DepthFrame), CaptureError> {
        let frames = self.pipeline.wait(Some(FRAME_TIMEOUT)).map_err(rs)?;
        self.align.queue(frames).map_err(rs)?;
        let aligned = self.align.wait(FRAME_TIMEOUT).map_err(rs)?;
        let colour = aligned.frames_of_type::<ColorFrame>().into_iter().next();
        let depth = aligned.frames_of_type::<DepthFrame>().into_iter().next();
        colour
            .zip(depth)
            .ok_or_else(|| device("the camera sent no colour and depth pair".into()))
    }

    /// The colour frame's exposure on `CLOCK_MONOTONIC`.
    fn exposure_ns(&mut self, colour: &ColorFrame) -> Result<u64, CaptureError> {
        let stamp_ns = (colour.timestamp() * 1e6).round() as i128;
        match colour.timestamp_domain() {
            Rs2TimestampDomain::GlobalTime => Ok(self.clock.to_monotonic(stamp_ns)),
            // The host's time at the frame's arrival (no metadata from the driver): the
            // exposure was about a frame's readout before.
            Rs2TimestampDomain::SystemTime => Ok(self
                .clock
                .to_monotonic(stamp_ns)
                .saturating_sub(self.frame_period_ns)),
            Rs2TimestampDomain::HardwareClock => Err(device(
                "frames carry only the camera's own clock (hardware time domain), which cannot be \
                 paired with the arm's pose: enable global time (RS2_OPTION_GLOBAL_TIME_ENABLED)"
                    .into(),
            )),
        }
    }

    /// The system clock's offset from `CLOCK_MONOTONIC` as measured (ns), its uncertainty (ns)
    /// and drift (ns per s).
    pub fn clock_offset(&self) -> Option<(i128, u64, f64)> {
        self.clock.offset()
    }
}

/// The colour stream's intrinsics with the depth frames' units.
fn intrinsics_of(
    colour: &ColorFrame,
    depth: &DepthFrame,
) -> Result<CameraIntrinsics, CaptureError> {
    let intrinsics = colour.stream_profile().intrinsics().map_err(rs)?;
    Ok(CameraIntrinsics {
        width: intrinsics.width() as u32,
        height: intrinsics.height() as u32,
        fx: f64::from(intrinsics.fx()),
        fy: f64::from(intrinsics.fy()),
        cx: f64::from(intrinsics.ppx()),
        cy: f64::from(intrinsics.ppy()),
        // The f32's shortest decimal (0.001, not 0.0010000000475).
        depth_scale: depth
            .depth_units()
            .map_err(rs)?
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

    fn capture(&mut self, _state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let (colour, depth) = self.aligned()?;
        let exposure_ns = self.exposure_ns(&colour)?;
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
        }))
    }
}
