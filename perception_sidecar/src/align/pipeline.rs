//! The alignment pipeline: keyframe prepared once per subtask, then per live frame target
//! mask (given or localised) → keypoints → robust GICP → `ΔT_cam`, with figures and timings.

use std::path::Path;
use std::time::Instant;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::Validate;
use osil_shared::field::{count_in_range, in_range, FieldError};
use osil_shared::frame::{Mask, RgbdFrame, CUT_OFF_MARGIN_PX};
use osil_shared::se3::{check_rigid, frobenius_from_identity};
use serde::{Deserialize, Serialize};

use super::AlignError;
use crate::cloud::{sample_points, valid_pixels, voxel_downsample, Cloud, DepthFilter, View};
use crate::localize::config::LocalizerConfig;
use crate::localize::geometric::LocalizeParams;
use crate::localize::signature::TargetSignature;
use crate::localize::{PreparedTarget, TargetLocalizer};
use crate::models::runtime::ModelError;
use crate::register::gicp::{GicpParams, PreparedCloud, MIN_POINTS};
use crate::register::planar::{PlanarOutline, PlanarParams};
pub use crate::register::robust::Prior;
use crate::register::robust::{align_robust, RobustParams, RobustResult};

/// Keypoint extraction settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeypointParams {
    /// Points sampled uniformly from the mask (the paper's uniform mask sampling).
    pub points: usize,
    /// Seed of the sampling (deterministic results for a given input).
    pub seed: u64,
    /// Voxel size for downsampling after sampling (m); 0 = off.
    pub voxel_m: f64,
    /// Depth validity.
    pub depth: DepthFilter,
}

impl Default for KeypointParams {
    fn default() -> Self {
        Self {
            points: 2000,
            seed: 7,
            voxel_m: 0.0,
            depth: DepthFilter::default(),
        }
    }
}

/// Everything the alignment reads from its TOML file (`--config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// Keypoints.
    pub keypoints: KeypointParams,
    /// GICP.
    pub gicp: GicpParams,
    /// The robust stage (`[ransac]` in the file: the paper applies RANSAC around GICP; ours
    /// is a deterministic scan of turned starting points, see [`crate::register::robust`]).
    #[serde(rename = "ransac")]
    pub robust: RobustParams,
    /// Which localiser finds the target in live frames.
    pub localizer: LocalizerConfig,
    /// Weight-free localisation.
    pub localize: LocalizeParams,
    /// In-plane refinement of flat targets.
    pub planar: PlanarParams,
    /// The least a registration must reach to be returned as a `ΔT_cam`.
    pub quality: QualityParams,
}

/// The quality floor of a registration: below it the alignment is refused as
/// [`AlignError::BelowQuality`] (the ALIGN loop then treats the frame as one without the
/// target) rather than returned as a `ΔT_cam` that would move the arm on a wrong fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityParams {
    /// Least share of the live keypoints within `gicp.inlier_m` of the keyframe cloud.
    pub min_fitness: f64,
    /// Least number of such inliers.
    pub min_inliers: usize,
    /// Largest camera translation a `ΔT_cam` may hold (m): the arm's reach is under a metre,
    /// so a larger one is a wrong fit, not a motion.
    pub max_translation_m: f64,
}

impl Default for QualityParams {
    fn default() -> Self {
        Self {
            // Correct registrations in the trials reach 0.316 and more (50 trials, 5 tasks);
            // the all-255 mask that once moved the arm 12 cm gave 0.05.
            min_fitness: 0.2,
            min_inliers: MIN_POINTS,
            max_translation_m: 1.0,
        }
    }
}

/// What a registration is judged on besides its `ΔT_cam`.
struct Judged<'a> {
    robust: &'a RobustResult,
    live_points: usize,
    cut_off: bool,
}

impl QualityParams {
    fn check(&self) -> Result<(), FieldError> {
        in_range("min_fitness", self.min_fitness, 0.0, 1.0, "")?;
        count_in_range("min_inliers", self.min_inliers, 0, 1_000_000)?;
        in_range(
            "max_translation_m",
            self.max_translation_m,
            1e-3,
            10.0,
            " m",
        )
    }

    /// `Ok` when `delta_cam`, registered as `judged` from the live input `what`, is a rigid
    /// motion and reaches the floor. A cut-off target's `ΔT_cam` is not used (only its
    /// centring step), so its quality is not judged.
    fn judge(
        &self,
        judged: &Judged,
        delta_cam: &Isometry3<f64>,
        what: &Path,
    ) -> Result<(), AlignError> {
        check_rigid(&delta_cam.to_homogeneous()).map_err(|e| AlignError::NoRigidPose {
            file: what.to_path_buf(),
            why: e.to_string(),
        })?;
        if judged.cut_off {
            return Ok(());
        }
        match self.shortfall(judged.robust, judged.live_points, delta_cam) {
            None => Ok(()),
            Some(why) => Err(AlignError::BelowQuality {
                file: what.to_path_buf(),
                why,
            }),
        }
    }

    /// Why `robust` (giving `delta_cam`) falls below the floor, if it does.
    fn shortfall(
        &self,
        robust: &RobustResult,
        live_points: usize,
        delta_cam: &Isometry3<f64>,
    ) -> Option<String> {
        let inliers = (robust.fitness * live_points as f64).round() as usize;
        let shift = delta_cam.translation.vector.norm();
        if robust.fitness.is_nan() || robust.fitness < self.min_fitness {
            Some(format!(
                "fitness {:.3} is below quality.min_fitness {}",
                robust.fitness, self.min_fitness
            ))
        } else if inliers < self.min_inliers {
            Some(format!(
                "{inliers} inliers are fewer than quality.min_inliers {}",
                self.min_inliers
            ))
        } else if shift.is_nan() || shift > self.max_translation_m {
            Some(format!(
                "the camera would move {shift:.3} m, beyond quality.max_translation_m {} m",
                self.max_translation_m
            ))
        } else {
            None
        }
    }
}

impl Validate for AlignConfig {
    fn validate(&self) -> Result<(), FieldError> {
        self.localizer.check().map_err(|e| e.within("localizer"))?;
        self.keypoints.check().map_err(|e| e.within("keypoints"))?;
        self.gicp.check().map_err(|e| e.within("gicp"))?;
        self.robust.check().map_err(|e| e.within("ransac"))?;
        self.localize.check().map_err(|e| e.within("localize"))?;
        self.planar.check().map_err(|e| e.within("planar"))?;
        self.quality.check().map_err(|e| e.within("quality"))
    }
}

impl AlignConfig {
    /// The localiser `[localizer]` selects, its models loaded and checked (once per run).
    pub fn build_localizer(&self) -> Result<Box<dyn TargetLocalizer>, ModelError> {
        self.localizer.build(&self.localize, self.keypoints.depth)
    }
}

impl KeypointParams {
    /// Enough points to register, and a depth range that is one.
    fn check(&self) -> Result<(), FieldError> {
        count_in_range("points", self.points, MIN_POINTS, 1_000_000)?;
        in_range("voxel_m", self.voxel_m, 0.0, 0.1, " m")?;
        let d = &self.depth;
        in_range("depth.max_m", d.max_m, 1e-3, 20.0, " m")?;
        if !(d.min_m >= 0.0 && d.min_m < d.max_m) {
            let problem = format!("must be ≥ 0 and below max_m ({} vs {})", d.min_m, d.max_m);
            return Err(FieldError::new("depth.min_m", problem));
        }
        Ok(())
    }
}

/// Time spent per stage (ms).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StageTimings {
    /// Finding the target in the live frame (0 when a mask was given).
    pub localize: f64,
    /// Sampling and back-projecting the live keypoints.
    pub keypoints: f64,
    /// Live kd-tree and covariances.
    pub prepare: f64,
    /// Hypotheses, GICP and scoring.
    pub register: f64,
    /// All of the above.
    pub total: f64,
}

/// The result the `align` command prints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Alignment {
    /// `ΔT_cam` with `P ≈ ΔT_cam·P*`: `T_O_cam(keyframe) = T_O_cam(live)·ΔT_cam`.
    pub delta_cam: Isometry3<f64>,
    /// Inlier fraction of the live points.
    pub fitness: f64,
    /// RMSE of the inliers (m).
    pub rmse_m: f64,
    /// GICP iterations over all stages.
    pub iterations: usize,
    /// Keyframe keypoints (`align`'s `--source`).
    pub keyframe_points: usize,
    /// Live keypoints (`align`'s `--target`).
    pub live_points: usize,
    /// Stage timings of the live side.
    pub timing_ms: StageTimings,
    /// Whether the live target reaches the image border and could not be registered all the
    /// same (only part of it is seen: a flat target whose outline in view pins its pose
    /// counts as registered).
    pub cut_off: bool,
    /// The translation-only `ΔT_cam` that brings the live target's centre to where the
    /// keyframe shows it: the safe step toward a target that is cut off.
    pub centring_delta_cam: Isometry3<f64>,
}

impl Alignment {
    /// `‖ΔT_cam − I‖_F`.
    pub fn frobenius(&self) -> f64 {
        frobenius_from_identity(&self.delta_cam)
    }
}

/// The keyframe side, prepared once per subtask and reused for every live frame.
pub struct PreparedKeyframe {
    /// Source keypoints P* (keyframe camera frame).
    pub cloud: Cloud,
    /// Their kd-tree and covariances.
    pub prepared: PreparedCloud,
    /// What the localiser looks for.
    pub signature: TargetSignature,
    /// A flat target's outline in its plane (when in-plane refinement is on).
    pub outline: Option<PlanarOutline>,
}

fn keypoints(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    mask: &Mask,
    params: &KeypointParams,
    what: &Path,
) -> Result<Cloud, AlignError> {
    let pixels = valid_pixels(frame, camera, &params.depth, Some(mask));
    if pixels.len() < MIN_POINTS {
        return Err(AlignError::TooFewPoints {
            file: what.to_path_buf(),
            usable: pixels.len(),
            mask_pixels: mask.count(),
            needed: MIN_POINTS,
        });
    }
    let mut cloud = sample_points(frame, camera, &pixels, params.points, params.seed);
    if params.voxel_m > 0.0 {
        cloud = voxel_downsample(&cloud, params.voxel_m);
        if cloud.len() < MIN_POINTS {
            return Err(AlignError::TooFewAfterDownsampling {
                file: what.to_path_buf(),
                left: cloud.len(),
            });
        }
    }
    Ok(cloud)
}

/// Whether alignment can work on a plan's keyframe at all, by the rules it runs by: the
/// keyframe prepares (enough of the target's pixels with usable depth, enough points after
/// downsampling) and shows the whole target, clear of the image border. `what` names the
/// keyframe in errors.
pub fn check_keyframe(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    mask: &Mask,
    config: &AlignConfig,
    what: &Path,
) -> Result<(), AlignError> {
    PreparedKeyframe::new(frame, camera, mask, config, what)?;
    if mask.is_cut_off() {
        return Err(AlignError::KeyframeCutOff {
            file: what.to_path_buf(),
            margin_px: CUT_OFF_MARGIN_PX,
        });
    }
    Ok(())
}

impl PreparedKeyframe {
    /// How far in front of the keyframe's camera its target stands (m, the keypoints' mean
    /// depth).
    pub fn depth_m(&self) -> f64 {
        self.cloud.centroid().z
    }

    /// Samples the keyframe's object and prepares it; `what` names the input in errors.
    pub fn new(
        frame: &RgbdFrame,
        camera: &CameraIntrinsics,
        mask: &Mask,
        config: &AlignConfig,
        what: &Path,
    ) -> Result<Self, AlignError> {
        let cloud = keypoints(frame, camera, mask, &config.keypoints, what)?;
        let prepared = PreparedCloud::new(&cloud.points, config.gicp.neighbours);
        let signature = TargetSignature::of(&cloud.points, &cloud.colors);
        let outline = (config.planar.enabled && signature.is_flat())
            .then(|| {
                PlanarOutline::new(frame, camera, mask, &cloud.points, &config.keypoints.depth)
            })
            .flatten();
        Ok(Self {
            cloud,
            prepared,
            signature,
            outline,
        })
    }
}

/// Where the live frame's target mask comes from.
pub enum LiveTarget<'a> {
    /// A given mask.
    Mask(&'a Mask),
    /// Found by a localiser primed with the keyframe's object.
    Localize(&'a dyn PreparedTarget),
}

/// A flat target's registration refined by its outline in the plane (when the keyframe has
/// one); returns the live → keyframe transform and whether the target stays cut off by the
/// image border (a border-cut target counts as registered when the outline in view pins all
/// three in-plane degrees of freedom).
fn refine_flat(
    keyframe: &PreparedKeyframe,
    live: &RgbdFrame,
    camera: &CameraIntrinsics,
    mask: &Mask,
    robust: &RobustResult,
    prior: &Prior,
    config: &AlignConfig,
) -> (Isometry3<f64>, bool) {
    let cut_off = mask.is_cut_off();
    let Some(outline) = &keyframe.outline else {
        return (robust.live_to_keyframe, cut_off);
    };
    let view = View {
        frame: live,
        camera,
        filter: &config.keypoints.depth,
    };
    let fit = outline.refine(
        &view,
        mask,
        &robust.live_to_keyframe,
        &prior.expected_rotation(),
        &config.planar,
    );
    match fit.filter(|f| !cut_off || f.keyframe_covered >= config.planar.min_covered_when_cut) {
        Some(fit) => (fit.correction * robust.live_to_keyframe, false),
        None => (robust.live_to_keyframe, cut_off),
    }
}

/// What an alignment saw on the way to its answer, for the run's log: the live target's
/// mask (found or given) and the keypoints sampled in it, as far as it got.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// The live target's mask.
    pub mask: Option<Mask>,
    /// Its keypoints (live camera frame).
    pub live_cloud: Option<Cloud>,
}

/// Aligns one live frame to a prepared keyframe; `prior` is what the caller knows besides the
/// two views (the ALIGN loop: its last estimate carried along the arm's motion, the vertical
/// from the arm's poses; [`Prior::default`] for nothing); `what` names the live input in
/// errors.
pub fn align_live(
    keyframe: &PreparedKeyframe,
    live: &RgbdFrame,
    camera: &CameraIntrinsics,
    target: LiveTarget,
    prior: &Prior,
    config: &AlignConfig,
    what: &Path,
) -> Result<Alignment, AlignError> {
    align_live_into(
        keyframe,
        live,
        camera,
        target,
        prior,
        config,
        what,
        &mut Seen::default(),
    )
}

/// [`align_live`], keeping what it saw on the way in `seen` (the mask, the live keypoints:
/// as far as it got, also when it fails after finding the target).
///
/// Long because it is the per-frame stages in order (target, keypoints, live cloud,
/// registration, flat refinement, quality), each timed into the result.
#[allow(clippy::too_many_arguments)] // align_live's seven, and where to keep what it saw
pub fn align_live_into(
    keyframe: &PreparedKeyframe,
    live: &RgbdFrame,
    camera: &CameraIntrinsics,
    target: LiveTarget,
    prior: &Prior,
    config: &AlignConfig,
    what: &Path,
    seen: &mut Seen,
) -> Result<Alignment, AlignError> {
    let t0 = Instant::now();
    let mask = match target {
        LiveTarget::Mask(m) => seen.mask.insert(m.clone()),
        LiveTarget::Localize(target) => {
            seen.mask
                .insert(target.localize(live, camera).map_err(|source| {
                    AlignError::TargetNotFound {
                        file: what.to_path_buf(),
                        source,
                    }
                })?)
        }
    };
    let mask = &*mask;
    let t1 = Instant::now();
    let cloud = seen
        .live_cloud
        .insert(keypoints(live, camera, mask, &config.keypoints, what)?);
    let cloud = &*cloud;
    let t2 = Instant::now();
    let prepared = PreparedCloud::new(&cloud.points, config.gicp.neighbours);
    let t3 = Instant::now();
    let robust = align_robust(
        &prepared,
        &keyframe.prepared,
        &config.gicp,
        &config.robust,
        prior,
    );
    let (live_to_keyframe, cut_off) =
        refine_flat(keyframe, live, camera, mask, &robust, prior, config);
    let t4 = Instant::now();
    let delta_cam = live_to_keyframe.inverse();
    let shift = cloud.centroid() - keyframe.cloud.centroid();
    let judged = Judged {
        robust: &robust,
        live_points: cloud.len(),
        cut_off,
    };
    config.quality.judge(&judged, &delta_cam, what)?;
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(Alignment {
        delta_cam,
        fitness: robust.fitness,
        rmse_m: robust.rmse_m,
        iterations: robust.iterations,
        keyframe_points: keyframe.cloud.len(),
        live_points: cloud.len(),
        timing_ms: StageTimings {
            localize: ms(t0, t1),
            keypoints: ms(t1, t2),
            prepare: ms(t2, t3),
            register: ms(t3, t4),
            total: ms(t0, t4),
        },
        cut_off,
        centring_delta_cam: Isometry3::translation(shift.x, shift.y, shift.z),
    })
}
