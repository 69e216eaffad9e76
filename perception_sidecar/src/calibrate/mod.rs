//! Markerless hand-eye calibration: from where the arm starts, the camera sees a static rigid
//! object on the table (any object: the operator chooses the start pose); the arm visits
//! poses that turn the camera about it ([`poses`]); each view of the object is registered
//! against the first with the project's own localiser and GICP ([`crate::align`]), which gives
//! the camera's motion `B_i`, while the arm's states give the hand's `A_i`; `A·X = X·B` is
//! solved for `X = T_ee_cam` ([`solve`]); every view is then registered again from the
//! motion that solution predicts, and solved again; last, every pair of the views it kept is
//! registered ([`pairs`]) and the solution refined over all of them. A poor solution is
//! refused, naming what to change.

pub mod pairs;
pub mod poses;
pub mod solve;

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::WorkspaceBox;
use osil_shared::frame::{Mask, RgbdFrame};
use osil_shared::ipc::RobotState;
use osil_shared::se3::{isometry_from_franka, isometry_to_rows};
use serde::Serialize;

use crate::align::files::central_object;
use crate::align::pipeline::{align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior};
use crate::align::AlignError;
use crate::link::SidecarLink;
use crate::localize::{KeyframeObject, PreparedTarget, TargetLocalizer};
use crate::models::runtime::ModelError;
use crate::run::rig::{await_rest, move_to, Rig, RigError};
use pairs::{register_pairs, PairView};
use poses::{visit_poses, VisitPlan};
use solve::{residuals, Conditioning, Motion, Residual, SolveError};

/// How long one move between poses may take (rig time, ns).
const MOVE_TIMEOUT_NS: u64 = 20_000_000_000;
/// How long the arm may take to rest after it (rig time, ns).
const REST_TIMEOUT_NS: u64 = 10_000_000_000;
/// The most a view's residual may be before the solution is refused: the object moved
/// between views, or its shape does not pin its pose (a sphere, a plain box side).
const MAX_RESIDUAL_MM: f64 = 5.0;
const MAX_RESIDUAL_DEG: f64 = 1.0;
/// A view whose residual is three times the median and this much more is an outlier.
const OUTLIER_FLOOR_MM: f64 = 1.0;
const OUTLIER_FLOOR_DEG: f64 = 0.2;
/// Registrations of every view: from the nominal calibration, then from the solution.
const REGISTRATION_PASSES: usize = 2;

/// How a calibration runs.
#[derive(Debug, Clone)]
pub struct CalibrationConfig {
    /// The poses to visit.
    pub visits: VisitPlan,
    /// Where the arm may go.
    pub workspace: WorkspaceBox,
    /// The registration's settings.
    pub align: AlignConfig,
    /// Keep every view here as `<view>.color.png|.depth.png` (for audit).
    pub save_frames: Option<PathBuf>,
}

/// Why a calibration could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The rig (link, camera) failed.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The first view shows no object to calibrate on.
    #[error("the first view: {0} (start with a static rigid object on the table in the middle of the view)")]
    NoObject(AlignError),
    /// The localiser could not be built or primed.
    #[error("the localiser: {0}")]
    Localizer(String),
    /// The controller refused or did not finish a move.
    #[error("moving to pose {pose}: {why}")]
    Move {
        /// The pose.
        pose: usize,
        /// Why.
        why: String,
    },
    /// The motions cannot give `X`.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// A view could not be kept.
    #[error(transparent)]
    SaveFrame(#[from] osil_shared::file_error::FileError),
    /// A solution that does not explain the views.
    #[error("the solution leaves view {view} {mm:.1} mm / {deg:.2}° off (at most {MAX_RESIDUAL_MM} mm / {MAX_RESIDUAL_DEG}°): the object moved between views, or its shape does not pin its pose — calibrate on another object (one with corners, not a ball)")]
    PoorFit {
        /// The worst view.
        view: usize,
        /// Its translation residual (mm).
        mm: f64,
        /// Its rotation residual (degrees).
        deg: f64,
    },
}

impl From<ModelError> for CalibrationError {
    fn from(e: ModelError) -> Self {
        CalibrationError::Localizer(e.to_string())
    }
}

/// One visited view.
#[derive(Debug, Clone, Serialize)]
pub struct View {
    /// Its number (0 is the first, the reference).
    pub index: usize,
    /// The registration's inlier share.
    pub fitness: Option<f64>,
    /// How much the hand turned from the first view (degrees).
    pub turn_deg: f64,
    /// The hand's motion from the first view, `A = T_O_ee(0)⁻¹·T_O_ee(i)`, row-major (for
    /// solving again with another tool).
    pub hand_motion: [[f64; 4]; 4],
    /// The camera's registered motion `B = T_cam(0)⁻¹·T_cam(i)`, row-major, if registered.
    pub camera_motion: Option<[[f64; 4]; 4]>,
    /// `A·X` against `X·B` with the solution.
    pub residual: Option<Residual>,
    /// Why the view was not used.
    pub unused: Option<String>,
}

/// What a calibration found (`calibrate --json`).
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    /// `T_ee_cam`, refined, row-major.
    #[serde(rename = "T_ee_cam")]
    pub t_ee_cam: [[f64; 4]; 4],
    /// Park and Martin's closed form, row-major.
    pub closed_form: [[f64; 4]; 4],
    /// The refinement over the views' motions from the first view alone, row-major.
    pub from_first_view: [[f64; 4]; 4],
    /// The pairs of views registered against each other for the final refinement.
    pub pairs: PairCount,
    /// How far the solution lies from the nominal calibration.
    pub from_nominal: Residual,
    /// How well the motions determine it.
    pub conditioning: Conditioning,
    /// Every view.
    pub views: Vec<View>,
}

impl Calibration {
    /// The refined `T_ee_cam`.
    pub fn transform(&self) -> Isometry3<f64> {
        osil_shared::se3::isometry_from_rows(&self.t_ee_cam).expect("a solved transform is rigid")
    }
}

/// Calibrates the camera of `rig` (its calibration the nominal one) through `link`, from the
/// pose the arm rests at; the arm returns there at the end.
pub fn calibrate(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &CalibrationConfig,
) -> Result<Calibration, CalibrationError> {
    let nominal = rig.hand_eye();
    let start = await_rest(rig, link, REST_TIMEOUT_NS)?.map_err(|f| CalibrationError::Move {
        pose: 0,
        why: format!("coming to rest where the calibration starts: {f:?}"),
    })?;
    let home = pose_of(&start.o_t_ee_c)?;
    let (first, at0) = rig.capture(link)?;
    keep(config, 0, &first)?;
    let localizer = config.align.build_localizer()?;
    let reference = Reference::new(&first, &at0, rig, localizer.as_ref(), config)?;
    let targets = visit_poses(
        &reference.t_o_ee0,
        &nominal,
        &reference.keyframe.cloud.centroid(),
        &config.visits,
        &config.workspace,
    );
    let mut captured = Vec::new();
    for (i, target_pose) in targets.iter().enumerate() {
        go_to(rig, link, target_pose, i + 1)?;
        let (frame, at) = rig.capture(link)?;
        keep(config, i + 1, &frame)?;
        captured.push((frame, pose_of(&at.o_t_ee)?));
    }
    go_to(rig, link, &home, 0)?;
    let (solution, mut views) = register_and_solve(&reference, &captured, config)?;
    let joint = refine_over_pairs(
        &reference,
        &first,
        &captured,
        &views,
        &solution.refined,
        config,
    );
    let used = views.iter_mut().filter(|v| v.residual.is_some());
    for (view, r) in used.zip(residuals(&solution.used, &joint.x)) {
        view.residual = Some(r);
    }
    let apart = nominal.inverse() * joint.x;
    Ok(Calibration {
        t_ee_cam: isometry_to_rows(&joint.x),
        closed_form: isometry_to_rows(&solution.closed),
        from_first_view: isometry_to_rows(&solution.refined),
        pairs: joint.pairs,
        from_nominal: Residual {
            mm: apart.translation.vector.norm() * 1e3,
            deg: apart.rotation.angle().to_degrees(),
        },
        conditioning: Conditioning::of(&solution.used),
        views,
    })
}

/// Registers every `captured` view (its frame and hand pose; view `k + 1`) and solves for
/// `X`: from the nominal calibration's guess (with the robust stage's scan of turned starts),
/// then again from the first solution's prediction alone — a view that settled in a nearby
/// wrong minimum of its registration the first time now starts at the one the other views
/// agree on. The last pass's solution and every view's record, the reference first.
fn register_and_solve(
    reference: &Reference,
    captured: &[(RgbdFrame, Isometry3<f64>)],
    config: &CalibrationConfig,
) -> Result<(Solution, Vec<View>), CalibrationError> {
    let mut x = reference.nominal;
    let mut last = None;
    for pass in 0..REGISTRATION_PASSES {
        let mut views = vec![View {
            index: 0,
            fitness: Some(1.0),
            turn_deg: 0.0,
            hand_motion: isometry_to_rows(&Isometry3::identity()),
            camera_motion: Some(isometry_to_rows(&Isometry3::identity())),
            residual: None,
            unused: None,
        }];
        let mut motions = Vec::new();
        for (frame, t_o_ee) in captured {
            let index = views.len();
            let (view, motion) = reference.view(index, frame, t_o_ee, &x, pass > 0, config);
            if let Some(m) = motion {
                motions.push((index, m));
            }
            views.push(view);
        }
        let solution = solve_without_outliers(motions, &mut views)?;
        x = solution.refined;
        last = Some((solution, views));
    }
    Ok(last.expect("at least one pass"))
}

/// How many pairs of views the final refinement registered.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PairCount {
    /// Registered and used.
    pub used: usize,
    /// That could not be registered.
    pub failed: usize,
    /// Registered, but left out as disagreeing with the rest.
    pub left_out: usize,
}

/// The final refinement: `X` and the pairs it rests on.
struct Joint {
    x: Isometry3<f64>,
    pairs: PairCount,
}

/// Every pair of the views the solution `x` kept (the first and those with a residual)
/// registered against each other from `x`'s prediction, and `x` refined over all the pairs;
/// `x` as it is when too few pairs register.
fn refine_over_pairs(
    reference: &Reference,
    first: &RgbdFrame,
    captured: &[(RgbdFrame, Isometry3<f64>)],
    views: &[View],
    x: &Isometry3<f64>,
    config: &CalibrationConfig,
) -> Joint {
    let mut kept = Vec::new();
    for view in views
        .iter()
        .filter(|v| v.index == 0 || v.residual.is_some())
    {
        let (frame, a, mask) = if view.index == 0 {
            (first, Isometry3::identity(), reference.mask.clone())
        } else {
            let (frame, t_o_ee) = &captured[view.index - 1];
            let Ok(mask) = reference.target.localize(frame, &reference.camera) else {
                continue;
            };
            (frame, reference.t_o_ee0.inverse() * t_o_ee, mask)
        };
        let what = PathBuf::from(format!("view {}", view.index));
        let Ok(keyframe) =
            PreparedKeyframe::new(frame, &reference.camera, &mask, &config.align, &what)
        else {
            continue;
        };
        kept.push(PairView {
            frame,
            mask,
            keyframe,
            a,
        });
    }
    let (motions, failed) = register_pairs(&kept, &reference.camera, x, &config.align);
    let floor = Residual {
        mm: OUTLIER_FLOOR_MM,
        deg: OUTLIER_FLOOR_DEG,
    };
    if motions.len() < solve::MIN_MOTIONS {
        return Joint {
            x: *x,
            pairs: PairCount {
                used: 0,
                failed,
                left_out: motions.len(),
            },
        };
    }
    let (refined, left_out) = solve::refine_measured(&motions, x, floor);
    Joint {
        x: refined,
        pairs: PairCount {
            used: motions.len() - left_out,
            failed,
            left_out,
        },
    }
}

/// The first view: the object every other view is registered against, and the hand's pose.
struct Reference<'l> {
    mask: Mask,
    keyframe: PreparedKeyframe,
    target: Box<dyn PreparedTarget + 'l>,
    camera: CameraIntrinsics,
    nominal: Isometry3<f64>,
    t_o_ee0: Isometry3<f64>,
}

impl<'l> Reference<'l> {
    /// The most central object of `first` (exposed with the arm in `at0`) on `rig`'s camera,
    /// prepared for registration and for `localizer` to find again.
    fn new(
        first: &RgbdFrame,
        at0: &RobotState,
        rig: &dyn Rig,
        localizer: &'l dyn TargetLocalizer,
        config: &CalibrationConfig,
    ) -> Result<Self, CalibrationError> {
        let camera = rig.camera().intrinsics();
        let path = PathBuf::from("the first view");
        let mask = central_object(first, &path, &camera, &config.align)
            .map_err(CalibrationError::NoObject)?;
        let keyframe = PreparedKeyframe::new(first, &camera, &mask, &config.align, &path)
            .map_err(CalibrationError::NoObject)?;
        let target = localizer
            .prepare(&KeyframeObject {
                frame: first,
                mask: &mask,
                camera: &camera,
                signature: &keyframe.signature,
            })
            .map_err(|e| CalibrationError::Localizer(e.to_string()))?;
        Ok(Self {
            mask,
            keyframe,
            target,
            camera,
            nominal: rig.hand_eye(),
            t_o_ee0: pose_of(&at0.o_t_ee)?,
        })
    }

    /// View `index`: `frame`, exposed with the hand at `t_o_ee`, registered against the first
    /// from the camera motion that the hand's and `x`, a hand-eye transform, predict;
    /// `predicted_only` keeps to that start (no scan of turned starts: `x` is a solution the
    /// other views agree on). Its record, and its motion if the object was registered.
    fn view(
        &self,
        index: usize,
        frame: &RgbdFrame,
        t_o_ee: &Isometry3<f64>,
        x: &Isometry3<f64>,
        predicted_only: bool,
        config: &CalibrationConfig,
    ) -> (View, Option<Motion>) {
        let a = self.t_o_ee0.inverse() * t_o_ee;
        let mut view = View {
            index,
            fitness: None,
            turn_deg: a.rotation.angle().to_degrees(),
            hand_motion: isometry_to_rows(&a),
            camera_motion: None,
            residual: None,
            unused: None,
        };
        let prior = Prior {
            live_to_keyframe: Some(x.inverse() * a * x),
            up: None,
            expected_turn: None,
        };
        let mut align = config.align.clone();
        align.robust.enabled &= !predicted_only;
        match self.register(
            frame,
            &prior,
            &align,
            &PathBuf::from(format!("view {index}")),
        ) {
            Ok((delta_cam, fitness)) => {
                let b = delta_cam.inverse();
                view.fitness = Some(fitness);
                view.camera_motion = Some(isometry_to_rows(&b));
                (view, Some(Motion { a, b }))
            }
            Err(why) => {
                view.unused = Some(why);
                (view, None)
            }
        }
    }

    /// Registers `frame` against the first view (the object found again in it): `ΔT_cam` and
    /// the fitness, or why the view cannot be used.
    fn register(
        &self,
        frame: &RgbdFrame,
        prior: &Prior,
        align: &AlignConfig,
        what: &Path,
    ) -> Result<(Isometry3<f64>, f64), String> {
        let object = self
            .target
            .localize(frame, &self.camera)
            .map_err(|e| e.to_string())?;
        if object.is_cut_off() {
            return Err("the object is cut off by the image border".into());
        }
        let target = LiveTarget::Mask(&object);
        let alignment = align_live(
            &self.keyframe,
            frame,
            &self.camera,
            target,
            prior,
            align,
            what,
        )
        .map_err(|e| e.to_string())?;
        Ok((alignment.delta_cam, alignment.fitness))
    }
}

/// A solution and the motions it rests on.
struct Solution {
    closed: Isometry3<f64>,
    refined: Isometry3<f64>,
    used: Vec<Motion>,
}

/// Solves for `X` from the registered `motions` (each with its view's index in `views`),
/// dropping, one at a time, a view whose registration disagrees with the rest (its residual
/// beyond three times the median and a floor) while at least two thirds of them remain;
/// writes each view's residual. The closed form, the refined solution and the motions used,
/// or why there is no solution the views agree on.
fn solve_without_outliers(
    mut motions: Vec<(usize, Motion)>,
    views: &mut [View],
) -> Result<Solution, CalibrationError> {
    let keep_at_least = (2 * motions.len()).div_ceil(3).max(solve::MIN_MOTIONS);
    loop {
        let used: Vec<Motion> = motions.iter().map(|(_, m)| *m).collect();
        let (closed, refined) = solve::solve(&used)?;
        let found = residuals(&used, &refined);
        for ((view, _), r) in motions.iter().zip(&found) {
            views[*view].residual = Some(*r);
        }
        let Residual { mm, deg } = solve::median_residual(&found);
        let score = |r: &Residual| (r.mm / mm.max(1e-9)).max(r.deg / deg.max(1e-9));
        let worst = (0..found.len())
            .max_by(|&a, &b| score(&found[a]).total_cmp(&score(&found[b])))
            .expect("solve needs motions");
        let r = found[worst];
        let outlier = r.mm > 3.0 * mm + OUTLIER_FLOOR_MM || r.deg > 3.0 * deg + OUTLIER_FLOOR_DEG;
        if outlier && motions.len() > keep_at_least {
            let (view, _) = motions.remove(worst);
            views[view].residual = None;
            views[view].unused = Some(format!(
                "an outlier: its registration disagrees with the others' by {:.1} mm / {:.2}°",
                r.mm, r.deg
            ));
            continue;
        }
        if r.mm > MAX_RESIDUAL_MM || r.deg > MAX_RESIDUAL_DEG {
            return Err(CalibrationError::PoorFit {
                view: motions[worst].0,
                mm: r.mm,
                deg: r.deg,
            });
        }
        return Ok(Solution {
            closed,
            refined,
            used,
        });
    }
}

/// Keeps view `index` in the configured directory, if there is one.
fn keep(
    config: &CalibrationConfig,
    index: usize,
    frame: &RgbdFrame,
) -> Result<(), CalibrationError> {
    if let Some(dir) = &config.save_frames {
        std::fs::create_dir_all(dir)
            .map_err(|e| osil_shared::file_error::FileError::new(dir, e))?;
        frame.save(&dir.join(index.to_string()))?;
    }
    Ok(())
}

/// Moves to `pose` (view `index`) and waits until the arm rests there.
fn go_to(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    pose: &Isometry3<f64>,
    index: usize,
) -> Result<(), CalibrationError> {
    if let Err(f) = move_to(rig, link, 0, pose, MOVE_TIMEOUT_NS)? {
        return Err(CalibrationError::Move {
            pose: index,
            why: format!("{f:?}"),
        });
    }
    if let Err(f) = await_rest(rig, link, REST_TIMEOUT_NS)? {
        return Err(CalibrationError::Move {
            pose: index,
            why: format!("coming to rest: {f:?}"),
        });
    }
    Ok(())
}

/// A state's pose, which a controller always publishes rigid.
fn pose_of(m: &[f64; 16]) -> Result<Isometry3<f64>, CalibrationError> {
    isometry_from_franka(m).map_err(|e| CalibrationError::Move {
        pose: 0,
        why: format!("the controller published a non-rigid pose: {e}"),
    })
}
