//! ONNX Runtime through `ort` with `load-dynamic`: the shared library comes from the PyPI
//! `onnxruntime` wheel (`scripts/install_onnxruntime.sh` installs it and prints its path for
//! `ORT_DYLIB_PATH`), loaded once per process. Sessions take their threads, graph optimisation
//! level and execution providers from config, and are checked against the inputs and outputs
//! the stage needs: a wrong model is refused with what was expected and what was found.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::ArrayD;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{Outlet, Tensor};
use serde::{Deserialize, Serialize};

/// The environment variable naming the ONNX Runtime library.
pub const LIBRARY_VARIABLE: &str = "ORT_DYLIB_PATH";

/// How much ONNX Runtime may rewrite the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimization {
    /// None.
    Disable,
    /// Semantics-preserving rewrites.
    Basic,
    /// Also node fusions.
    Extended,
    /// Everything, layout changes included.
    All,
}

/// Where a session runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Provider {
    /// The CPU (always available).
    Cpu,
    /// CUDA, where the GPU runtime exists.
    Cuda,
    /// TensorRT, where it exists.
    Tensorrt,
}

/// `[runtime]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// The ONNX Runtime library; `ORT_DYLIB_PATH` when absent.
    pub library: Option<PathBuf>,
    /// Threads one session may use within an operator.
    pub threads: usize,
    /// Graph optimisation.
    pub optimization: Optimization,
    /// Execution providers in order of preference (ONNX Runtime falls back along the list,
    /// and to the CPU).
    pub execution_providers: Vec<Provider>,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            library: None,
            threads: 1,
            optimization: Optimization::All,
            execution_providers: vec![Provider::Cpu],
        }
    }
}

/// Why a model could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// No library to load.
    #[error("ONNX Runtime is not found: set {LIBRARY_VARIABLE} (`bash scripts/install_onnxruntime.sh` prints it) or [runtime] library")]
    NoLibrary,
    /// ONNX Runtime failed.
    #[error("{what}: ONNX Runtime: {message}")]
    Runtime {
        /// The library or model concerned.
        what: String,
        /// Its message.
        message: String,
    },
    /// The model's inputs or outputs are not what the stage needs.
    #[error("{model}: not the model this stage needs\n  expected {expected}\n  found    {found}")]
    WrongModel {
        /// The model file.
        model: String,
        /// What the stage needs.
        expected: String,
        /// What the model has.
        found: String,
    },
}

fn runtime(what: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::Runtime {
        what: what.display().to_string(),
        message: e.to_string(),
    }
}

static ENVIRONMENT: OnceLock<Result<Environment, String>> = OnceLock::new();

/// The process's ONNX Runtime environment, loading the library on first use (later calls
/// reuse it, whatever library they name).
pub fn environment(config: &RuntimeConfig) -> Result<&'static Environment, ModelError> {
    let library = config
        .library
        .clone()
        .or_else(|| std::env::var_os(LIBRARY_VARIABLE).map(PathBuf::from))
        .ok_or(ModelError::NoLibrary)?;
    ENVIRONMENT
        .get_or_init(|| {
            ort::init_from(&library)
                .map_err(|e| e.to_string())?
                .with_name("osil")
                .build()
                .map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|message| ModelError::Runtime {
            what: library.display().to_string(),
            message: message.clone(),
        })
}

/// A tensor a stage needs: its name (any of the exporters' spellings) and shape (`None` for
/// a dimension of any size).
#[derive(Debug, Clone, Copy)]
pub struct TensorSpec {
    /// Accepted names.
    pub names: &'static [&'static str],
    /// Dimensions.
    pub shape: &'static [Option<i64>],
}

/// The inputs and outputs a stage needs (f32 tensors).
#[derive(Debug, Clone, Copy)]
pub struct ModelSpec {
    /// Inputs, in the order [`ModelSession::run`] takes them.
    pub inputs: &'static [TensorSpec],
    /// Outputs, in the order it returns them.
    pub outputs: &'static [TensorSpec],
}

fn describe_spec(specs: &[TensorSpec]) -> String {
    let one = |s: &TensorSpec| {
        let dims: Vec<String> = s
            .shape
            .iter()
            .map(|d| d.map_or("?".into(), |n| n.to_string()))
            .collect();
        format!("{} [{}]", s.names.join("|"), dims.join(", "))
    };
    specs.iter().map(one).collect::<Vec<_>>().join(", ")
}

fn describe_outlets(outlets: &[Outlet]) -> String {
    outlets
        .iter()
        .map(|o| {
            let dims = o.dtype().tensor_shape().map_or("not a tensor".into(), |s| {
                let d: Vec<String> = s
                    .iter()
                    .map(|&n| if n < 0 { "?".into() } else { n.to_string() })
                    .collect();
                format!("[{}]", d.join(", "))
            });
            format!("{} {dims}", o.name())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The outlet matching `spec`: one of its names, its rank, its fixed dimensions (a model's
/// dynamic dimension fits any).
fn find<'o>(outlets: &'o [Outlet], spec: &TensorSpec) -> Option<&'o Outlet> {
    outlets.iter().find(|o| {
        spec.names.contains(&o.name())
            && o.dtype().tensor_shape().is_some_and(|shape| {
                shape.len() == spec.shape.len()
                    && shape
                        .iter()
                        .zip(spec.shape)
                        .all(|(&have, want)| have < 0 || want.is_none_or(|w| w == have))
            })
    })
}

/// A loaded model checked against its stage's [`ModelSpec`].
pub struct ModelSession {
    session: Session,
    path: PathBuf,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl ModelSession {
    /// Loads `path` with `config` and checks it against `spec`.
    pub fn load(path: &Path, config: &RuntimeConfig, spec: &ModelSpec) -> Result<Self, ModelError> {
        let environment = environment(config)?;
        let level = match config.optimization {
            Optimization::Disable => GraphOptimizationLevel::Disable,
            Optimization::Basic => GraphOptimizationLevel::Level1,
            Optimization::Extended => GraphOptimizationLevel::Level2,
            Optimization::All => GraphOptimizationLevel::All,
        };
        let providers: Vec<_> = config
            .execution_providers
            .iter()
            .map(|p| match p {
                Provider::Cpu => ort::ep::CPU::default().build(),
                Provider::Cuda => ort::ep::CUDA::default().build(),
                Provider::Tensorrt => ort::ep::TensorRT::default().build(),
            })
            .collect();
        let session = Session::builder(environment)
            .and_then(|b| Ok(b.with_intra_threads(config.threads.max(1))?))
            .and_then(|b| Ok(b.with_optimization_level(level)?))
            .and_then(|b| Ok(b.with_execution_providers(providers)?))
            .and_then(|mut b| b.commit_from_file(path))
            .map_err(|e| runtime(path, e))?;
        let resolve = |outlets: &[Outlet], specs: &[TensorSpec]| -> Option<Vec<String>> {
            specs
                .iter()
                .map(|s| find(outlets, s).map(|o| o.name().to_string()))
                .collect()
        };
        let wrong = |session: &Session| ModelError::WrongModel {
            model: path.display().to_string(),
            expected: format!(
                "inputs {}; outputs {}",
                describe_spec(spec.inputs),
                describe_spec(spec.outputs)
            ),
            found: format!(
                "inputs {}; outputs {}",
                describe_outlets(session.inputs()),
                describe_outlets(session.outputs())
            ),
        };
        let (Some(inputs), Some(outputs)) = (
            resolve(session.inputs(), spec.inputs),
            resolve(session.outputs(), spec.outputs),
        ) else {
            return Err(wrong(&session));
        };
        Ok(Self {
            session,
            path: path.to_path_buf(),
            inputs,
            outputs,
        })
    }

    /// Runs the model on `inputs` (in the spec's order); returns the outputs in the spec's
    /// order.
    pub fn run(&mut self, inputs: Vec<ArrayD<f32>>) -> Result<Vec<ArrayD<f32>>, ModelError> {
        let path = self.path.clone();
        let values = inputs
            .into_iter()
            .zip(&self.inputs)
            .map(|(array, name)| {
                let tensor = Tensor::from_array(array).map_err(|e| runtime(&path, e))?;
                Ok((name.clone(), tensor.into_dyn()))
            })
            .collect::<Result<Vec<_>, ModelError>>()?;
        let outputs = self.session.run(values).map_err(|e| runtime(&path, e))?;
        self.outputs
            .iter()
            .map(|name| {
                outputs[name.as_str()]
                    .try_extract_array::<f32>()
                    .map(|view| view.to_owned())
                    .map_err(|e| runtime(&path, e))
            })
            .collect()
    }
}
