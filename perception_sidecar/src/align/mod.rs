//! The alignment instrument of the method (the paper's f_align): from a keyframe view and a
//! live view of the target object to the camera motion `ΔT_cam` with `P ≈ ΔT_cam · P*`
//! (ARCHITECTURE.md), so that `T_O_cam(keyframe) = T_O_cam(live) · ΔT_cam`.
//!
//! [`pipeline`] is the per-frame path (target mask → keypoints → robust GICP → `ΔT_cam`);
//! [`files`] runs it on frames and masks on disk (`perception_sidecar align`).

pub mod files;
pub mod pipeline;

use std::path::PathBuf;

use osil_shared::config::ConfigError;
use osil_shared::file_error::FileError;

use crate::localize::LocalizeError;
use crate::models::runtime::ModelError;

/// Why an alignment gave no `ΔT_cam`; every variant names the input at fault (a file, or
/// the live view of a subtask).
#[derive(Debug, thiserror::Error)]
pub enum AlignError {
    /// Too few of the mask's pixels have usable depth to register.
    #[error("{}: too few valid points: {usable} of the mask's {mask_pixels} pixels have usable depth (need {needed})", file.display())]
    TooFewPoints {
        /// The input.
        file: PathBuf,
        /// Pixels with usable depth.
        usable: usize,
        /// The mask's pixels.
        mask_pixels: usize,
        /// The least registration works with.
        needed: usize,
    },
    /// Voxel downsampling left too few points.
    #[error("{}: too few points after voxel downsampling ({left})", file.display())]
    TooFewAfterDownsampling {
        /// The input.
        file: PathBuf,
        /// Points left.
        left: usize,
    },
    /// A frame does not have the camera's size.
    #[error("{}: size {found:?} differs from camera.json's {}×{}", file.display(), expected.0, expected.1)]
    SizeMismatch {
        /// The frame's colour image.
        file: PathBuf,
        /// Its size.
        found: (u32, u32),
        /// The camera's.
        expected: (u32, u32),
    },
    /// Registration ended in a matrix that is not a rigid motion.
    #[error("{}: registration produced no usable pose: {why}", file.display())]
    NoRigidPose {
        /// The live input.
        file: PathBuf,
        /// How it is not rigid.
        why: String,
    },
    /// The registration fell below the configured quality floor (`[quality]`).
    #[error("{}: registration refused: {why}", file.display())]
    BelowQuality {
        /// The live input.
        file: PathBuf,
        /// Which floor it missed, by how much.
        why: String,
    },
    /// The localiser found no target in the live view.
    #[error("{}: {source}", file.display())]
    TargetNotFound {
        /// The live input.
        file: PathBuf,
        /// Why.
        source: LocalizeError,
    },
    /// The keyframe shows no object to align to (no source mask given, none found).
    #[error("{}: {why}", file.display())]
    NoKeyframeObject {
        /// The keyframe.
        file: PathBuf,
        /// Why.
        why: String,
    },
    /// The keyframe's target reaches the image border: a live view that matches it is cut
    /// off too, and a cut-off target is only centred, never converged on.
    #[error("{}: the target reaches the image border (within {margin_px} px): a live view that matches this keyframe shows it cut off too, and alignment never converges on a cut-off target. Use a keyframe that shows the whole target (plan again, or record the approach with the whole target in view at its end)", file.display())]
    KeyframeCutOff {
        /// The keyframe.
        file: PathBuf,
        /// The margin it reaches into (pixels).
        margin_px: u32,
    },
    /// The localiser could not learn the keyframe's object.
    #[error("{}: the localiser: {source}", file.display())]
    Keyframe {
        /// The keyframe.
        file: PathBuf,
        /// Why.
        source: LocalizeError,
    },
    /// `camera.json`, a frame or a mask file.
    #[error(transparent)]
    File(#[from] FileError),
    /// The alignment config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The neural localiser's models.
    #[error(transparent)]
    Model(#[from] ModelError),
}
