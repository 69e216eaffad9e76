//! The live RealSense camera (cargo feature `realsense`): colour and depth from
//! `realsense-rust`, depth aligned to colour by librealsense's own align block, intrinsics
//! from the colour stream's profile and the depth units from the depth frames.

use std::collections::HashSet;
use std::time::Duration;

use anyhow::Context as _;
use image::{ImageBuffer, Luma, RgbImage};
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::ipc::RobotState;
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, DepthFrame, FrameEx, PixelKind};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind};
use realsense_rust::pipeline::{ActivePipeline, InactivePipeline};
use realsense_rust::processing_blocks::align::Align;

use super::source::FrameSource;
use crate::align::frame::{DepthImage, RgbdFrame};

/// How long a frame may take to arrive.
const FRAME_TIMEOUT: Duration = Duration::from_secs(1);

fn rs(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("librealsense: {e}")
}

/// A RealSense streaming colour and aligned depth.
pub struct RealSenseSource {
    pipeline: ActivePipeline,
    align: Align,
    camera: CameraIntrinsics,
    t_ee_cam: Isometry3<f64>,
    name: String,
}

impl RealSenseSource {
    /// Starts the first RealSense found at `width`×`height` and `fps` (colour RGB8, depth Z16),
    /// mounted at `t_ee_cam` on the hand.
    pub fn open(
        width: usize,
        height: usize,
        fps: usize,
        t_ee_cam: Isometry3<f64>,
    ) -> anyhow::Result<Self> {
        let context = Context::new().map_err(rs)?;
        let devices = context.query_devices(HashSet::new());
        anyhow::ensure!(!devices.is_empty(), "no RealSense camera is connected");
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
        };
        let (colour, depth) = source.aligned().context("the first frames")?;
        let intrinsics = colour.stream_profile().intrinsics().map_err(rs)?;
        source.camera = CameraIntrinsics {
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
                .context("depth units")?,
        };
        source.name = format!("realsense {}×{} at {fps} fps", width, height);
        Ok(source)
    }

    /// The next colour frame and the depth aligned to it.
    fn aligned(&mut self) -> anyhow::Result<(ColorFrame, DepthFrame)> {
        let frames = self.pipeline.wait(Some(FRAME_TIMEOUT)).map_err(rs)?;
        self.align.queue(frames).map_err(rs)?;
        let aligned = self.align.wait(FRAME_TIMEOUT).map_err(rs)?;
        let colour = aligned.frames_of_type::<ColorFrame>().into_iter().next();
        let depth = aligned.frames_of_type::<DepthFrame>().into_iter().next();
        colour
            .zip(depth)
            .context("the camera sent no colour and depth pair")
    }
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

    fn capture(&mut self, _state: &RobotState) -> anyhow::Result<Option<RgbdFrame>> {
        let (colour, depth) = self.aligned()?;
        let (w, h) = (colour.width() as u32, colour.height() as u32);
        let mut color = RgbImage::new(w, h);
        for (p, px) in colour.iter().zip(color.pixels_mut()) {
            px.0 = match p {
                PixelKind::Rgb8 { r, g, b } => [*r, *g, *b],
                PixelKind::Bgr8 { b, g, r } => [*r, *g, *b],
                _ => anyhow::bail!("the colour stream is not RGB8"),
            };
        }
        let mut aligned: DepthImage = ImageBuffer::from_pixel(w, h, Luma([0u16]));
        for (p, px) in depth.iter().zip(aligned.pixels_mut()) {
            if let PixelKind::Z16 { depth } = p {
                px.0 = [*depth];
            }
        }
        Ok(Some(RgbdFrame {
            color,
            depth: aligned,
        }))
    }
}
