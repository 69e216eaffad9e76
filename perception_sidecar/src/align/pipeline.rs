//! The alignment pipeline: keyframe prepared once per subtask, then per live frame target
//! mask (given or localised) → keypoints → robust GICP → `ΔT_cam`, with figures and timings.

use std::path::Path;
use std::time::Instant;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::Validate;
use osil_shared::se3::{check_rigid, frobenius_from_identity};
use serde::{Deserialize, Serialize};

use super::cloud::{sample_points, valid_pixels, voxel_downsample, Cloud, DepthFilter};
use super::frame::{Mask, RgbdFrame};
use super::gicp::{GicpParams, PreparedCloud, MIN_POINTS};
use super::localize::{LocalizeParams, TargetLocalizer, TargetSignature};
use super::ransac::{align_robust, RansacParams};
use super::AlignError;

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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct AlignConfig {
    /// Keypoints.
    pub keypoints: KeypointParams,
    /// GICP.
    pub gicp: GicpParams,
    /// Robust stage.
    pub ransac: RansacParams,
    /// Weight-free localisation.
    pub localize: LocalizeParams,
}

impl Validate for AlignConfig {
    fn validate(&self) -> Result<(), (String, String)> {
        let bad = |f: &str, why: String| Err((f.to_string(), why));
        if self.keypoints.points < MIN_POINTS {
            return bad("keypoints.points", format!("must be at least {MIN_POINTS}"));
        }
        let d = &self.keypoints.depth;
        if !(d.min_m >= 0.0 && d.min_m < d.max_m) {
            return bad(
                "keypoints.depth.min_m",
                format!("must be ≥ 0 and below max_m ({} vs {})", d.min_m, d.max_m),
            );
        }
        if !(3..=100).contains(&self.gicp.neighbours) {
            return bad(
                "gicp.neighbours",
                format!("must be 3–100, got {}", self.gicp.neighbours),
            );
        }
        for (f, v) in [
            ("gicp.max_correspondence_m", self.gicp.max_correspondence_m),
            ("gicp.inlier_m", self.gicp.inlier_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("must be positive, got {v}"));
            }
        }
        if self.gicp.max_iterations == 0 {
            return bad("gicp.max_iterations", "must be at least 1".into());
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
    /// Keyframe (source) keypoints.
    pub source_points: usize,
    /// Live (target) keypoints.
    pub target_points: usize,
    /// Stage timings of the live side.
    pub timing_ms: StageTimings,
    /// Whether the live target reaches the image border (its registration is then
    /// unreliable: only part of it is seen).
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
        return Err(AlignError::file(
            what,
            format!("too few valid points: {} of the mask's {} pixels have usable depth (need {MIN_POINTS})", pixels.len(), mask.count()),
        ));
    }
    let mut cloud = sample_points(frame, camera, &pixels, params.points, params.seed);
    if params.voxel_m > 0.0 {
        cloud = voxel_downsample(&cloud, params.voxel_m);
        if cloud.len() < MIN_POINTS {
            return Err(AlignError::file(
                what,
                format!("too few points after voxel downsampling ({})", cloud.len()),
            ));
        }
    }
    Ok(cloud)
}

impl PreparedKeyframe {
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
        Ok(Self {
            cloud,
            prepared,
            signature,
        })
    }
}

/// Where the live frame's target mask comes from.
pub enum LiveTarget<'a> {
    /// A given mask.
    Mask(&'a Mask),
    /// Found by a localiser.
    Localize(&'a dyn TargetLocalizer),
}

/// Aligns one live frame to a prepared keyframe; `what` names the live input in errors.
pub fn align_live(
    keyframe: &PreparedKeyframe,
    live: &RgbdFrame,
    camera: &CameraIntrinsics,
    target: LiveTarget,
    config: &AlignConfig,
    what: &Path,
) -> Result<Alignment, AlignError> {
    let t0 = Instant::now();
    let localized;
    let mask = match target {
        LiveTarget::Mask(m) => m,
        LiveTarget::Localize(localizer) => {
            localized = localizer
                .localize(&keyframe.signature, live, camera)
                .map_err(|e| AlignError {
                    file: Some(what.to_path_buf()),
                    ..e
                })?;
            &localized
        }
    };
    let t1 = Instant::now();
    let cloud = keypoints(live, camera, mask, &config.keypoints, what)?;
    let t2 = Instant::now();
    let prepared = PreparedCloud::new(&cloud.points, config.gicp.neighbours);
    let t3 = Instant::now();
    let robust = align_robust(&prepared, &keyframe.prepared, &config.gicp, &config.ransac);
    let t4 = Instant::now();
    let delta_cam = robust.live_to_keyframe.inverse();
    let shift = cloud.centroid() - keyframe.cloud.centroid();
    check_rigid(&delta_cam.to_homogeneous()).map_err(|e| {
        AlignError::file(what, format!("registration produced no usable pose: {e}"))
    })?;
    let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
    Ok(Alignment {
        delta_cam,
        fitness: robust.fitness,
        rmse_m: robust.rmse_m,
        iterations: robust.iterations,
        source_points: keyframe.cloud.len(),
        target_points: cloud.len(),
        timing_ms: StageTimings {
            localize: ms(t0, t1),
            keypoints: ms(t1, t2),
            prepare: ms(t2, t3),
            register: ms(t3, t4),
            total: ms(t0, t4),
        },
        cut_off: mask.touches_border(2),
        centring_delta_cam: Isometry3::translation(shift.x, shift.y, shift.z),
    })
}
