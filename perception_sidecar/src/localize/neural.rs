//! The paper's neural target localiser: dense features of the keyframe sampled at keypoints
//! inside its object mask (once per subtask), matched by cosine similarity into each live
//! frame's feature grid, the matches' centre (or median) as the point prompt to SAM2, and
//! of SAM2's masks at that prompt the one most like the keyframe's object as the live target,
//! provided it is like it enough (the weight-free localiser's colour-and-size test: better
//! "target lost" than aligning to another object when the target is out of view). It
//! implements the same [`TargetLocalizer`] trait as the weight-free localiser and is selected
//! in config (`[localizer] kind = "neural"`).

use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

use osil_shared::camera::CameraIntrinsics;
use serde::{Deserialize, Serialize};

use osil_shared::frame::{Mask, RgbdFrame};

use super::signature::TargetSignature;
use super::{KeyframeObject, LocalizeError, PreparedTarget, TargetLocalizer};
use crate::cloud::{sample_points, valid_depth, valid_pixels, DepthFilter};
use crate::models::features::{
    candidate_regions, correspond, points_beside, prompt_point, FeatureGrid, FeatureParams, Match,
    PromptRule, ENCODER_SPEC,
};
use crate::models::runtime::{ModelError, ModelSession, RuntimeConfig, SessionTime};
use crate::models::sam2::{Sam2, Sam2Config, Segmentation};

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
    /// Positive points per SAM2 prompt: the prompt point and up to this many less one mutual
    /// matches spread over the region of similar patches it lies in (1: the point alone, the
    /// paper's). More points ask for the whole object where lighting splits it into faces:
    /// on real weights, stack_blocks seed 1 went from 0 of 4 trials at 1 point to 3 of 4 at 5.
    #[serde(default = "default_prompt_points")]
    pub prompt_points: usize,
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

fn default_prompt_points() -> usize {
    5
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

/// Where to prompt SAM2 in one live frame, from the keyframe's features there.
struct Prompts {
    /// The matches' prompt first, then the other strong regions' (distinct points).
    points: Vec<(f64, f64)>,
    /// The matches kept (similar enough, on usable depth).
    matches: Vec<Match>,
    /// Each patch's best similarity, 0 where its depth is unusable.
    scores: Vec<f32>,
}

impl PreparedTarget for FeatureTarget<'_> {
    fn localize(&self, live: &RgbdFrame, camera: &CameraIntrinsics) -> Result<Mask, LocalizeError> {
        let l = self.localizer;
        let min = l.config.min_similarity;
        let grid = l.features(live)?;
        let prompts = self.prompts(&grid, live, camera);
        if prompts.points.is_empty() {
            return Err(lost(format!(
                "no keyframe feature matches the live view with similarity ≥ {min}"
            )));
        }
        let mut sam2 = lock(&l.sam2);
        let mut embedding = Some(sam2.embed(&live.color).map_err(LocalizeError::Model)?);
        let mut rejected = Vec::new();
        for (i, &point) in prompts.points.iter().enumerate() {
            // The last try takes the embedding itself; earlier ones a copy.
            let take = if i + 1 == prompts.points.len() {
                embedding.take()
            } else {
                embedding.clone()
            };
            let embedded = take.expect("the embedding lasts until the last try");
            let mut points = vec![point];
            points.extend(points_beside(
                &grid,
                &prompts.scores,
                min,
                &prompts.matches,
                point,
                l.config.prompt_points.saturating_sub(1),
            ));
            let masks = sam2
                .segment(embedded, &points)
                .map_err(LocalizeError::Model)?;
            match self.most_like_the_keyframe(masks, live, camera) {
                Ok(mask) => return Ok(mask),
                Err(why) => rejected.push(format!("({:.0}, {:.0}): {why}", point.0, point.1)),
            }
        }
        Err(lost(format!(
            "no SAM2 mask at any prompt is the keyframe's object — {}",
            rejected.join("; ")
        )))
    }
}

impl FeatureTarget<'_> {
    /// The keyframe's features matched into `grid` (the live frame's), and the prompts they
    /// give: only where the depth is usable can the target be registered, so a patch without
    /// it (the hand, what it holds, a hole) is no place to prompt.
    fn prompts(&self, grid: &FeatureGrid, live: &RgbdFrame, camera: &CameraIntrinsics) -> Prompts {
        let l = self.localizer;
        let min = l.config.min_similarity;
        let found = correspond(&self.sources, grid);
        // Each patch's centre checked once, for its matches and its score alike.
        let usable: Vec<bool> = (0..grid.columns * grid.rows)
            .map(|c| {
                let (u, v) = grid.centre(c % grid.columns, c / grid.columns);
                let (u, v) = (u.round().max(0.0) as u32, v.round().max(0.0) as u32);
                u < camera.width
                    && v < camera.height
                    && valid_depth(live, camera, &l.depth, u, v).is_some()
            })
            .collect();
        let matches: Vec<Match> = found
            .matches
            .into_iter()
            .filter(|m| m.similarity >= min && usable[m.cell.1 * grid.columns + m.cell.0])
            .collect();
        let scores: Vec<f32> = found
            .patch_scores
            .iter()
            .zip(&usable)
            .map(|(&s, &usable)| if usable { s } else { 0.0 })
            .collect();
        let mut points: Vec<(f64, f64)> = prompt_point(&matches, grid, l.config.prompt)
            .into_iter()
            .collect();
        for p in candidate_regions(grid, &scores, min) {
            if points.len() >= l.config.max_prompts.max(1) {
                break;
            }
            let distinct = |q: &(f64, f64)| (p.0 - q.0).hypot(p.1 - q.1) > DISTINCT_PROMPTS_PX;
            if points.iter().all(distinct) {
                points.push(p);
            }
        }
        Prompts {
            points,
            matches,
            scores,
        }
    }

    /// Of SAM2's masks at one prompt, the one most like the keyframe's object, if it passes
    /// the check; or why none does (the best similarity seen). Predicted IoU does not
    /// choose: at a point on a part (a button's cap) the part's mask often scores higher than
    /// the whole object's, and only the keyframe knows which one was meant.
    fn most_like_the_keyframe(
        &self,
        masks: Vec<Segmentation>,
        live: &RgbdFrame,
        camera: &CameraIntrinsics,
    ) -> Result<Mask, String> {
        let min = self.localizer.min_object_similarity;
        let best = masks
            .into_iter()
            .filter_map(|s| Some((self.similarity(&s.mask, live, camera)?, s.mask)))
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((similarity, mask)) if similarity >= min => Ok(mask),
            Some((similarity, _)) => Err(format!("best similarity {similarity:.2} (below {min})")),
            None => Err("no mask with usable depth".into()),
        }
    }

    /// How much `mask` looks like the keyframe's object (colour overlap × size agreement), or
    /// `None` when none of its pixels has usable depth.
    fn similarity(&self, mask: &Mask, live: &RgbdFrame, camera: &CameraIntrinsics) -> Option<f64> {
        let l = self.localizer;
        let pixels = valid_pixels(live, camera, &l.depth, Some(mask));
        if pixels.is_empty() {
            return None;
        }
        let cloud = sample_points(live, camera, &pixels, CHECK_POINTS, 1);
        let seen = TargetSignature::of(&cloud.points, &cloud.colors);
        Some(self.signature.similarity_in_view(&seen, mask.is_cut_off()))
    }
}
