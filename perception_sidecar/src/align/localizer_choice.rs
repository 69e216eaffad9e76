//! Which localiser finds the target in live frames (`[localizer]` of the alignment config):
//! the weight-free geometric one (default, nothing to load) or the neural one (dense
//! features + SAM2 through ONNX Runtime), built once per run.

use serde::{Deserialize, Serialize};

use super::localize::{GeometricLocalizer, TargetLocalizer};
use super::pipeline::AlignConfig;
use crate::models::localizer::{NeuralConfig, NeuralLocalizer};
use crate::models::runtime::ModelError;

/// The localiser kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LocalizerKind {
    /// Support plane, clusters, colour and size ([`GeometricLocalizer`]).
    #[default]
    Geometric,
    /// Dense features, correspondence and SAM2 ([`NeuralLocalizer`]).
    Neural,
}

/// `[localizer]` settings.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizerConfig {
    /// Which localiser runs.
    pub kind: LocalizerKind,
    /// The neural localiser's models and settings (`[localizer.neural]`), needed when
    /// `kind = "neural"`.
    pub neural: Option<NeuralConfig>,
}

impl LocalizerConfig {
    /// The field at fault and why, if these settings cannot build a localiser.
    pub fn problem(&self) -> Option<(String, String)> {
        let neural = match (self.kind, &self.neural) {
            (LocalizerKind::Geometric, _) => return None,
            (LocalizerKind::Neural, None) => return Some((
                "localizer.neural".into(),
                "missing: kind = \"neural\" needs the encoder and [localizer.neural.sam2] models"
                    .into(),
            )),
            (LocalizerKind::Neural, Some(n)) => n,
        };
        if neural.keypoints == 0 {
            return Some((
                "localizer.neural.keypoints".into(),
                "must be at least 1".into(),
            ));
        }
        if !(-1.0..=1.0).contains(&neural.min_similarity) {
            return Some((
                "localizer.neural.min_similarity".into(),
                format!("must be a cosine in [−1, 1], got {}", neural.min_similarity),
            ));
        }
        None
    }
}

/// The localiser `config` selects, its models loaded and checked.
pub fn build_localizer(config: &AlignConfig) -> Result<Box<dyn TargetLocalizer>, ModelError> {
    Ok(match (&config.localizer.kind, &config.localizer.neural) {
        (LocalizerKind::Neural, Some(neural)) => Box::new(NeuralLocalizer::load(
            neural,
            config.keypoints.depth,
            config.localize.min_similarity,
        )?),
        _ => Box::new(GeometricLocalizer {
            params: config.localize,
            depth: config.keypoints.depth,
        }),
    })
}
