//! The paper's neural target localiser: dense features of the keyframe sampled at keypoints
//! inside its object mask (once per subtask), matched by cosine similarity into each live
//! frame's feature grid, the matches' centre (or median) as the point prompt to SAM2, and
//! SAM2's best mask as the live target, provided it looks like the keyframe's object (the
//! weight-free localiser's colour-and-size test: better "target lost" than aligning to
//! another object when the target is out of view). It implements the same
//! [`TargetLocalizer`] trait as the weight-free localiser and is selected in config
//! (`[localizer] kind = "neural"`).

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

use osil_shared::camera::CameraIntrinsics;
use serde::{Deserialize, Serialize};

use osil_shared::frame::{Mask, RgbdFrame};

use super::signature::TargetSignature;
use super::{KeyframeObject, LocalizeError, PreparedTarget, TargetLocalizer};
use crate::cloud::{sample_points, valid_pixels, DepthFilter};
use crate::models::features::{
    candidate_regions, correspond, prompt_point, FeatureGrid, FeatureParams, PromptRule,
    ENCODER_SPEC,
};
use crate::models::runtime::{ModelError, ModelSession, RuntimeConfig, SessionTime};
use crate::models::sam2::{Sam2, Sam2Config};

/// `[localizer.neural]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeuralConfig {
    /// ONNX Runtime session settings, shared by the three models.
    #[serde(default)]
    pub runtime: RuntimeConfig,
    /// The dense-feature encoder export (DINOv2, PE-spatial).
    pub encoder: PathBuf,
    /// Its pre-processing and token layout.
    #[serde(default)]
    pub features: FeatureParams,
    /// Keypoints sampled uniformly in the keyframe's mask whose features are matched.
    #[serde(default = "default_keypoints")]
    pub keypoints: usize,
    /// How the prompt point is made from the matches.
    #[serde(default = "default_prompt")]
    pub prompt: PromptRule,
    /// Matches less similar than this (cosine) are not used.
    #[serde(default = "default_min_similarity")]
    pub min_similarity: f32,
    /// Prompts tried per frame: the matches' prompt first, then the next strongest regions of
    /// similar patches, until SAM2's mask passes the check against the keyframe's object
    /// (each further try is one decoder run).
    #[serde(default = "default_max_prompts")]
    pub max_prompts: usize,
    /// The SAM2 exports.
    pub sam2: Sam2Config,
}

fn default_keypoints() -> usize {
    100
}

fn default_prompt() -> PromptRule {
    PromptRule::Median
}

fn default_min_similarity() -> f32 {
    0.5
}

fn default_max_prompts() -> usize {
    3
}

/// Prompts nearer each other than this (pixels) give the same mask: one is tried.
const DISTINCT_PROMPTS_PX: f64 = 30.0;

/// Points of a live mask whose colour and size are compared with the keyframe's object.
const CHECK_POINTS: usize = 500;

/// The neural localiser: its three sessions, loaded once.
pub struct NeuralLocalizer {
    encoder: Mutex<ModelSession>,
    sam2: Mutex<Sam2>,
    config: NeuralConfig,
    depth: DepthFilter,
    /// The mask check's threshold (colour overlap × size agreement).
    min_object_similarity: f64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

fn lost(why: String) -> LocalizeError {
    LocalizeError::TargetLost { why }
}

impl NeuralLocalizer {
    /// Loads the encoder and SAM2 and checks their I/O. Keypoints are taken where `depth`
    /// says the depth is usable; a live mask less like the keyframe's object than
    /// `min_object_similarity` (colour overlap × size agreement) is not the target.
    pub fn load(
        config: &NeuralConfig,
        depth: DepthFilter,
        min_object_similarity: f64,
    ) -> Result<Self, ModelError> {
        Ok(Self {
            encoder: Mutex::new(ModelSession::load(
                &config.encoder,
                &config.runtime,
                &ENCODER_SPEC,
            )?),
            sam2: Mutex::new(Sam2::load(&config.sam2, &config.runtime)?),
            config: config.clone(),
            depth,
            min_object_similarity,
        })
    }

    fn features(&self, frame: &RgbdFrame) -> Result<FeatureGrid, LocalizeError> {
        FeatureGrid::of(
            &mut lock(&self.encoder),
            &frame.color,
            &self.config.features,
        )
        .map_err(LocalizeError::Model)
    }
}

/// The keyframe's features at its keypoints, and its object's colour and size.
struct FeatureTarget<'s> {
    localizer: &'s NeuralLocalizer,
    sources: Vec<Vec<f32>>,
    signature: TargetSignature,
}

impl TargetLocalizer for NeuralLocalizer {
    fn prepare<'s>(
        &'s self,
        keyframe: &KeyframeObject,
    ) -> Result<Box<dyn PreparedTarget + 's>, LocalizeError> {
        let pixels = valid_pixels(
            keyframe.frame,
            keyframe.camera,
            &self.depth,
            Some(keyframe.mask),
        );
        if pixels.is_empty() {
            return Err(LocalizeError::EmptyKeyframe);
        }
        let grid = self.features(keyframe.frame)?;
        let n = self.config.keypoints.clamp(1, pixels.len());
        // Evenly through the mask's pixels in scan order: uniform over the object.
        let sources = (0..n)
            .map(|i| {
                let (u, v, _) = pixels[i * pixels.len() / n];
                grid.sample(f64::from(u), f64::from(v))
            })
            .collect();
        Ok(Box::new(FeatureTarget {
            localizer: self,
            sources,
            signature: keyframe.signature.clone(),
        }))
    }

    fn model_time(&self) -> SessionTime {
        lock(&self.encoder).time() + lock(&self.sam2).time()
    }
}

impl PreparedTarget for FeatureTarget<'_> {
    fn localize(&self, live: &RgbdFrame, camera: &CameraIntrinsics) -> Result<Mask, LocalizeError> {
        let l = self.localizer;
        let min = l.config.min_similarity;
        let grid = l.features(live)?;
        let found = correspond(&self.sources, &grid);
        let matches: Vec<_> = found
            .matches
            .into_iter()
            .filter(|m| m.similarity >= min)
            .collect();
        let mut prompts: Vec<(f64, f64)> = prompt_point(&matches, &grid, l.config.prompt)
            .into_iter()
            .collect();
        for p in candidate_regions(&grid, &found.patch_scores, min) {
            if prompts.len() >= l.config.max_prompts.max(1) {
                break;
            }
            let distinct = |q: &(f64, f64)| (p.0 - q.0).hypot(p.1 - q.1) > DISTINCT_PROMPTS_PX;
            if prompts.iter().all(distinct) {
                prompts.push(p);
            }
        }
        if prompts.is_empty() {
            return Err(lost(format!(
                "no keyframe feature matches the live view with similarity ≥ {min}"
            )));
        }
        let mut sam2 = lock(&l.sam2);
        let mut embedding = Some(sam2.embed(&live.color).map_err(LocalizeError::Model)?);
        let mut rejected = Vec::new();
        for (i, &point) in prompts.iter().enumerate() {
            // The last try takes the embedding itself; earlier ones a copy.
            let take = if i + 1 == prompts.len() {
                embedding.take()
            } else {
                embedding.clone()
            };
            let embedded = take.expect("the embedding lasts until the last try");
            let mask = sam2
                .segment(embedded, point)
                .map_err(LocalizeError::Model)?
                .mask;
            match self.check(&mask, live, camera) {
                Ok(()) => return Ok(mask),
                Err(why) => rejected.push(format!("({:.0}, {:.0}): {why}", point.0, point.1)),
            }
        }
        Err(lost(format!(
            "SAM2's mask at each prompt is not the keyframe's object — {}",
            rejected.join("; ")
        )))
    }
}

impl FeatureTarget<'_> {
    /// Whether `mask` looks like the keyframe's object, or why not.
    fn check(
        &self,
        mask: &Mask,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<(), String> {
        let l = self.localizer;
        let pixels = valid_pixels(live, camera, &l.depth, Some(mask));
        if pixels.is_empty() {
            return Err("no pixel with usable depth".into());
        }
        let cloud = sample_points(live, camera, &pixels, CHECK_POINTS, 1);
        let seen = TargetSignature::of(&cloud.points, &cloud.colors);
        let similarity = self.signature.similarity_in_view(&seen, mask.is_cut_off());
        if similarity < l.min_object_similarity {
            return Err(format!(
                "similarity {similarity:.2} (below {})",
                l.min_object_similarity
            ));
        }
        Ok(())
    }
}
