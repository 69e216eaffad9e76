//! Finding the target object in a live frame, given the keyframe's object: the paper's
//! neural localiser (dense features matched into the live view, SAM2 prompted there;
//! [`neural`]) or the weight-free one (support plane, clusters, colour and size;
//! [`geometric`]), chosen in the alignment config ([`config`]). Both check what they find
//! against the keyframe object's [`signature`].

pub mod config;
pub mod geometric;
pub mod neural;
pub mod signature;

use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::{Mask, RgbdFrame};

use crate::models::runtime::{ModelError, SessionTime};
use signature::TargetSignature;

/// Why a localiser found no target in a frame, or could not learn the keyframe's object.
#[derive(Debug, thiserror::Error)]
pub enum LocalizeError {
    /// The frame has too little usable depth to look for anything in.
    #[error("only {found} valid depth readings in the live frame")]
    TooLittleDepth {
        /// Usable readings found.
        found: usize,
    },
    /// Nothing in view is the target.
    #[error("target lost: {why}")]
    TargetLost {
        /// What was seen instead.
        why: String,
    },
    /// The keyframe's mask gives nothing to learn from.
    #[error("the keyframe's mask has no pixel with usable depth")]
    EmptyKeyframe,
    /// A model failed to run.
    #[error(transparent)]
    Model(#[from] ModelError),
}

/// The keyframe's object as a localiser is shown it, once per subtask.
#[derive(Clone, Copy)]
pub struct KeyframeObject<'a> {
    /// The keyframe.
    pub frame: &'a RgbdFrame,
    /// The object's mask in it.
    pub mask: &'a Mask,
    /// The keyframe camera's intrinsics.
    pub camera: &'a CameraIntrinsics,
    /// The object's colour and size.
    pub signature: &'a TargetSignature,
}

/// Finds the target object in live frames: the weight-free
/// [`GeometricLocalizer`](geometric::GeometricLocalizer), or the
/// [`NeuralLocalizer`](neural::NeuralLocalizer), selected in config.
pub trait TargetLocalizer {
    /// Learns what to look for from the keyframe's object (once per subtask: the keyframe's
    /// features are computed here, not per live frame).
    fn prepare<'s>(
        &'s self,
        keyframe: &KeyframeObject,
    ) -> Result<Box<dyn PreparedTarget + 's>, LocalizeError>;

    /// The time its models took so far (none for a localiser without models).
    fn model_time(&self) -> SessionTime {
        SessionTime::default()
    }
}

/// A localiser primed with one keyframe's object.
pub trait PreparedTarget {
    /// The live frame's mask of that object.
    fn localize(&self, live: &RgbdFrame, camera: &CameraIntrinsics) -> Result<Mask, LocalizeError>;
}
