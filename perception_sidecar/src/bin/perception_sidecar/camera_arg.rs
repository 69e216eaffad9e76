//! `--camera` of `record`, `run` (and, later, `calibrate`): which frame source, opened from
//! `--from` and `--hand-eye`. The simulated camera needs a world, which each command makes
//! its own way, so it is opened by the caller.

use std::path::{Path, PathBuf};

use anyhow::Context;
use osil_shared::demo::HandEyeFile;
use osil_shared::frame_source::FrameSource;
use perception_sidecar::camera::recording::RecordingSource;
use perception_sidecar::camera::replay::ReplaySource;

/// Where the frames come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraChoice {
    /// The simulated wrist camera at the arm's reported pose.
    #[cfg(feature = "sim")]
    Sim,
    /// The frames of the demo directory `--from`, in order.
    Replay,
    /// The frames of the RealSense recording `--from FILE` (`.bag` or `.db3`), read in pure
    /// Rust, in order (with `--hand-eye`).
    Bag,
    /// A RealSense through librealsense (with `--hand-eye`; a build with `--features
    /// realsense`): the live camera, or the recording `--from FILE` played by librealsense.
    Realsense,
}

/// The camera options `run` and `calibrate` share.
#[derive(clap::Args)]
pub struct CameraArgs {
    /// The camera.
    #[cfg_attr(feature = "sim", arg(long, value_enum, default_value_t = CameraChoice::Sim))]
    #[cfg_attr(not(feature = "sim"), arg(long, value_enum))]
    pub camera: CameraChoice,
    /// The recording a `bag`, `replay` or `realsense` camera plays.
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// The hand-eye calibration `T_ee_cam` (`hand_eye.json`, or a bare 4×4 JSON matrix):
    /// needed for `realsense` and `bag`; for `sim` and `replay` it replaces the camera's own
    /// (`calibrate` plans its visits with it: the nominal one).
    #[arg(long)]
    pub hand_eye: Option<PathBuf>,
    /// With `--camera sim`: mount the simulated camera at this true `T_ee_cam` (the nominal
    /// mount otherwise), so that the calibration used can differ from the truth.
    #[cfg(feature = "sim")]
    #[arg(long)]
    pub sim_hand_eye: Option<PathBuf>,
    /// With `--camera sim`: seed of the scene's randomisation and the sensor noise (0: the
    /// scene as demonstrated).
    #[cfg(feature = "sim")]
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The live camera's frame rate.
    #[arg(long, default_value_t = 30.0)]
    pub rate_hz: f64,
}

impl CameraArgs {
    /// The camera these options name, when it is not the simulated one.
    pub fn open(&self) -> anyhow::Result<(Box<dyn FrameSource>, String)> {
        open_camera(
            self.camera,
            self.from.as_deref(),
            self.hand_eye.as_deref(),
            self.rate_hz,
        )
    }

    /// The simulated camera looking at `task`'s scene with the arm in `state`, mounted at
    /// `--sim-hand-eye`, and the calibration the command uses (`--hand-eye`, or the nominal).
    #[cfg(feature = "sim")]
    pub fn sim_camera(
        &self,
        task: osil_sim::Task,
        state: &osil_shared::ipc::RobotState,
    ) -> anyhow::Result<(osil_sim::SimCamera, nalgebra::Isometry3<f64>)> {
        use crate::sim_camera::{hand_eye_or_nominal, mounted_camera};
        let camera = mounted_camera(task, self.seed, state, self.sim_hand_eye.as_deref())?;
        Ok((camera, hand_eye_or_nominal(self.hand_eye.as_deref())?))
    }
}

/// A camera that is not the simulated one: `choice` with its recording `from`, the camera's
/// pose on the hand from `hand_eye`, at `rate_hz`; and what it is, for `meta.json`.
pub fn open_camera(
    choice: CameraChoice,
    from: Option<&Path>,
    hand_eye: Option<&Path>,
    rate_hz: f64,
) -> anyhow::Result<(Box<dyn FrameSource>, String)> {
    let needs_hand_eye = |what: &str| {
        let path = hand_eye.with_context(|| {
            format!("--camera {what} needs --hand-eye FILE (the camera's pose on the hand)")
        })?;
        Ok::<_, anyhow::Error>(HandEyeFile::load(path)?)
    };
    Ok(match choice {
        #[cfg(feature = "sim")]
        CameraChoice::Sim => anyhow::bail!("the simulated camera is opened by its command"),
        CameraChoice::Replay => {
            let from = from.context("--camera replay needs --from DEMO_DIR")?;
            (
                Box::new(ReplaySource::open(from)?),
                format!("recorded: replay of {}", from.display()),
            )
        }
        CameraChoice::Bag => {
            let from = from.context("--camera bag needs --from FILE (a .bag or .db3)")?;
            let t_ee_cam = needs_hand_eye("bag")?;
            (
                Box::new(RecordingSource::open(from, t_ee_cam)?),
                format!("recorded: {}", from.display()),
            )
        }
        CameraChoice::Realsense => (
            realsense(needs_hand_eye("realsense")?, rate_hz, from)?,
            from.map_or("recorded: live".into(), |f| {
                format!("recorded: librealsense playback of {}", f.display())
            }),
        ),
    })
}

/// The RealSense mounted at `t_ee_cam`: live at 640×480 and `rate_hz` fps, or, `from` a
/// recording, that recording played by librealsense.
#[cfg(feature = "realsense")]
fn realsense(
    t_ee_cam: nalgebra::Isometry3<f64>,
    rate_hz: f64,
    from: Option<&Path>,
) -> anyhow::Result<Box<dyn FrameSource>> {
    use perception_sidecar::camera::realsense::RealSenseSource;
    Ok(Box::new(match from {
        Some(path) => RealSenseSource::play(path, t_ee_cam)?,
        None => RealSenseSource::open(640, 480, rate_hz.round() as usize, t_ee_cam)?,
    }))
}

/// This build has no RealSense support.
#[cfg(not(feature = "realsense"))]
fn realsense(
    _t_ee_cam: nalgebra::Isometry3<f64>,
    _rate_hz: f64,
    _from: Option<&Path>,
) -> anyhow::Result<Box<dyn FrameSource>> {
    anyhow::bail!(
        "this build has no RealSense: build with `cargo build --release --features perception_sidecar/realsense` on a machine with librealsense2 (README, \"Deploying on a real Franka\"; scripts/with_librealsense.sh links the one in the pyrealsense2 wheel)"
    )
}
