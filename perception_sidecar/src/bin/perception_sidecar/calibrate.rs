//! `perception_sidecar calibrate`: markerless hand-eye calibration against a serving
//! controller, from the pose the arm rests at (the camera looking at a static rigid object);
//! writes `T_ee_cam` in the format of `config/hand_eye_d435.json`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use nalgebra::Isometry3;
use osil_shared::config::{load_toml, Backend, ControllerConfig, Pacing};
use osil_shared::demo::ros_hand_eye::{easy_handeye_yaml, is_yaml};
use osil_shared::demo::{write_json, HandEyeFile};
use osil_shared::file_error::FileError;
use osil_shared::ipc::RobotState;
use perception_sidecar::align::pipeline::AlignConfig;
use perception_sidecar::calibrate::poses::VisitPlan;
use perception_sidecar::calibrate::{calibrate, Calibration, CalibrationConfig};
use perception_sidecar::link::SidecarLink;
use perception_sidecar::run::live_rig::LiveRig;
use perception_sidecar::run::preflight::check_serving;

use crate::camera_arg::CameraArgs;
#[cfg(feature = "sim")]
use crate::camera_arg::CameraChoice;

/// `calibrate`'s arguments.
#[derive(Args)]
pub struct CalibrateArgs {
    /// The serving controller's config (its [link] instance and workspace).
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    source: CameraArgs,
    /// With `--camera sim`: the scene the camera looks at.
    #[cfg(feature = "sim")]
    #[arg(long, default_value = "stack_blocks")]
    task: String,
    /// With `--camera sim`: first bring the camera 32 cm from this body of the scene,
    /// looking at it (as an operator would; the arm is used where it rests otherwise).
    #[cfg(feature = "sim")]
    #[arg(long)]
    start_at: Option<String>,
    /// With `--camera sim`: sim (osil-sim's world, seen through the controller serving
    /// `--config`) or mujoco (the MuJoCo world: the calibration brings up its own controller
    /// from `--config` over the scene, its files beside `--out` in OUT.world/; a build with
    /// the `mujoco` feature).
    #[cfg(feature = "sim")]
    #[arg(long, value_enum, default_value_t = crate::args::WorldArg::Sim)]
    world: crate::args::WorldArg,
    /// Poses to visit besides the first.
    #[arg(long, default_value_t = VisitPlan::default().poses)]
    poses: usize,
    /// The camera's turn about the object (degrees).
    #[arg(long, default_value_t = VisitPlan::default().rotation_deg)]
    rotation_deg: f64,
    /// The translation added to each turn (m).
    #[arg(long, default_value_t = VisitPlan::default().translation_m)]
    translation_m: f64,
    /// Registration settings (TOML, as for `align --config`).
    #[arg(long)]
    align_config: Option<PathBuf>,
    /// Keep every view in this directory (`<view>.color.png|.depth.png`).
    #[arg(long)]
    save_frames: Option<PathBuf>,
    /// Where to write `T_ee_cam`: the `hand_eye.json` format, or easy_handeye's YAML for a
    /// `.yaml` name (to `panda_hand_tcp` and `camera_color_optical_frame`).
    #[arg(long)]
    out: PathBuf,
    /// Print the whole result (every view's residual, the conditioning) as JSON.
    #[arg(long)]
    json: bool,
}

/// Calibrates, writes `--out`, and prints the result.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let controller: ControllerConfig = load_toml(&args.config)?;
    let align: AlignConfig = match &args.align_config {
        Some(path) => load_toml(path)?,
        None => AlignConfig::default(),
    };
    let config = CalibrationConfig {
        visits: VisitPlan {
            poses: args.poses,
            rotation_deg: args.rotation_deg,
            translation_m: args.translation_m,
        },
        workspace: controller.workspace,
        align,
        save_frames: args.save_frames.clone(),
    };
    #[cfg(feature = "sim")]
    if args.world == crate::args::WorldArg::Mujoco {
        if args.source.camera != CameraChoice::Sim {
            anyhow::bail!("--world mujoco is the simulated camera's world: add --camera sim");
        }
        let calibration = in_mujoco(args, &config)?;
        write_calibration(&args.out, &calibration.transform())?;
        return report(args, &calibration);
    }
    let mut link = SidecarLink::open(&controller.link)?;
    let state = link
        .wait_for_controller(Duration::from_secs(5))
        .with_context(|| {
            format!(
                "{}: no controller serves this link: start `rt_controller --config {} serve`",
                args.config.display(),
                args.config.display()
            )
        })?;
    check_serving(&state, &args.config)?;
    let virtual_clock =
        controller.arm.backend == Backend::Mock && controller.arm.sim.pacing == Pacing::Virtual;
    let calibration = solve(args, &controller, &config, &mut link, state, virtual_clock)?;
    write_calibration(&args.out, &calibration.transform())?;
    report(args, &calibration)
}

/// Writes `t_ee_cam` to `path`: as easy_handeye saves it for a `.yaml` or `.yml` (to the
/// Franka's TCP and the colour optical frame, for ROS tools), in the `hand_eye.json` format
/// otherwise.
fn write_calibration(path: &Path, t_ee_cam: &Isometry3<f64>) -> anyhow::Result<()> {
    if is_yaml(path) {
        let text = easy_handeye_yaml(t_ee_cam, "panda_hand_tcp", "camera_color_optical_frame");
        std::fs::write(path, text).map_err(|e| FileError::new(path, e))?;
    } else {
        write_json(path, &HandEyeFile::new(t_ee_cam))?;
    }
    Ok(())
}

/// The calibration on the rig `args` ask for.
fn solve(
    args: &CalibrateArgs,
    controller: &ControllerConfig,
    config: &CalibrationConfig,
    link: &mut SidecarLink,
    state: RobotState,
    virtual_clock: bool,
) -> anyhow::Result<Calibration> {
    #[cfg(feature = "sim")]
    if args.source.camera == CameraChoice::Sim {
        use perception_sidecar::eval::lagged_camera::LaggedCamera;
        use perception_sidecar::eval::sim_rig::{LatencyModel, SimRig};
        let task = crate::args::task_named(&args.task)?;
        let (camera, nominal) = args.source.sim_camera(task, &state)?;
        let start = match &args.start_at {
            Some(name) => Some(sim_start(&camera, name, &nominal)?),
            None => None,
        };
        if virtual_clock {
            let mut rig = SimRig::on_virtual_clock(camera, state, LatencyModel::default())
                .calibrated(nominal);
            move_to_start(&mut rig, link, start)?;
            return Ok(calibrate(&mut rig, link, config)?);
        }
        let camera = LaggedCamera::new(camera, LatencyModel::default().camera_ms);
        let mut rig = LiveRig::new(
            camera,
            link.history()?,
            state,
            controller.tracking.max_age_ms,
        )
        .calibrated(nominal);
        move_to_start(&mut rig, link, start)?;
        return Ok(calibrate(&mut rig, link, config)?);
    }
    if virtual_clock {
        anyhow::bail!(
            "{}: arm.sim.pacing = \"virtual\": a camera that is not simulated needs the controller on the wall clock",
            args.config.display()
        );
    }
    let (camera, _) = args.source.open()?;
    let mut rig = LiveRig::new(
        camera,
        link.history()?,
        state,
        controller.tracking.max_age_ms,
    );
    Ok(calibrate(&mut rig, link, config)?)
}

/// The calibration in the MuJoCo world: its own controller from `--config` on the virtual
/// clock, over `--task`'s scene as demonstrated, the camera truly at `--sim-hand-eye`.
#[cfg(feature = "mujoco")]
fn in_mujoco(args: &CalibrateArgs, config: &CalibrationConfig) -> anyhow::Result<Calibration> {
    use perception_sidecar::eval::mujoco::stage::bring_up;
    use perception_sidecar::eval::options::{ArmChoice, ClockChoice};
    use perception_sidecar::eval::sim_rig::{LatencyModel, SimRig};
    use perception_sidecar::eval::trials::serve_table;
    let task = crate::args::task_named(&args.task)?;
    let world = task.scene();
    let instance = format!("calibrate-{}", std::process::id());
    let table = serve_table(
        &args.config,
        ArmChoice::Mock,
        ClockChoice::Virtual,
        &instance,
    )?;
    let truth = crate::sim_camera::hand_eye_or_nominal(args.source.sim_hand_eye.as_deref())?;
    let nominal = crate::sim_camera::hand_eye_or_nominal(args.source.hand_eye.as_deref())?;
    let dir = args.out.with_extension("world");
    let params = osil_mujoco::PhysicalParams::nominal(&world);
    let stage = bring_up(
        &table,
        &dir,
        &instance,
        &world,
        &params,
        args.source.seed,
        &truth,
    )?;
    let mut link = stage.link;
    let state = link
        .latest_state()
        .context("no robot state from the MuJoCo world's controller")?;
    let start = match &args.start_at {
        Some(name) => Some(sim_start(&stage.camera, name, &nominal)?),
        None => None,
    };
    let mut rig =
        SimRig::on_virtual_clock(stage.camera, state, LatencyModel::default()).calibrated(nominal);
    move_to_start(&mut rig, &mut link, start)?;
    let calibration = calibrate(&mut rig, &mut link, config)?;
    drop(link);
    let _ = stage.controller.stop();
    Ok(calibration)
}

/// Without the MuJoCo world, `--world mujoco` is refused by name.
#[cfg(all(feature = "sim", not(feature = "mujoco")))]
fn in_mujoco(_args: &CalibrateArgs, _config: &CalibrationConfig) -> anyhow::Result<Calibration> {
    Err(perception_sidecar::eval::trials::no_mujoco().into())
}

/// Where the simulated operator brings the hand: the camera (as mounted at `nominal`) 32 cm
/// from the body `name` of `camera`'s world, looking at it.
#[cfg(feature = "sim")]
fn sim_start(
    camera: &dyn osil_sim::SimulatedCamera,
    name: &str,
    nominal: &nalgebra::Isometry3<f64>,
) -> anyhow::Result<nalgebra::Isometry3<f64>> {
    let world = camera.world();
    let body = world.body_index(name).with_context(|| {
        let names: Vec<_> = world.bodies.iter().map(|b| b.name.as_str()).collect();
        format!("--start-at {name:?}: the scene has {}", names.join(", "))
    })?;
    let (centre, _) = world.bodies[body].bounding_sphere();
    Ok(osil_sim::camera::looking_at(&centre, 0.32, nominal))
}

/// Moves the arm to `start`, if there is one, and waits until it is there.
#[cfg(feature = "sim")]
fn move_to_start(
    rig: &mut dyn perception_sidecar::run::Rig,
    link: &mut SidecarLink,
    start: Option<nalgebra::Isometry3<f64>>,
) -> anyhow::Result<()> {
    let Some(pose) = start else { return Ok(()) };
    if let Err(f) = perception_sidecar::run::rig::move_to(rig, link, 0, &pose, 20_000_000_000)? {
        anyhow::bail!("moving to the start pose: {f:?}");
    }
    Ok(())
}

/// Prints the views' residuals, the conditioning and the result (or all of it as JSON).
fn report(args: &CalibrateArgs, c: &Calibration) -> anyhow::Result<()> {
    if args.json {
        println!("{}", serde_json::to_string_pretty(c)?);
        return Ok(());
    }
    for v in &c.views {
        match (&v.residual, &v.unused) {
            (Some(r), _) => println!(
                "view {:2}: turned {:5.1}°, fitness {:.2}, residual {:.2} mm / {:.3}°",
                v.index,
                v.turn_deg,
                v.fitness.unwrap_or(0.0),
                r.mm,
                r.deg
            ),
            (None, Some(why)) => println!("view {:2}: not used: {why}", v.index),
            (None, None) => println!("view {:2}: the reference", v.index),
        }
    }
    let k = &c.conditioning;
    println!(
        "conditioning: largest turn {:.1}°, axis spread {:.2} / {:.2}",
        k.max_rotation_deg, k.second_axis, k.third_axis
    );
    println!(
        "T_ee_cam {:.1} mm / {:.2}° from the nominal; written to {}",
        c.from_nominal.mm,
        c.from_nominal.deg,
        args.out.display()
    );
    Ok(())
}
