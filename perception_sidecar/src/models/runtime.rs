//! ONNX Runtime through `ort` with `load-dynamic`: the shared library comes from the PyPI
//! `onnxruntime` wheel (`scripts/install_onnxruntime.sh` installs it and prints its path for
//! `ORT_DYLIB_PATH`), loaded once per process. Sessions take their threads, graph optimisation
//! level and execution providers from config, and are checked against the inputs and outputs
//! the stage needs: a wrong model is refused with what was expected and what was found.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use ndarray::ArrayD;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{DynValue, Outlet, Tensor, TensorElementType};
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
/// a dimension of any size). Its element type is the model's: values are converted from and
/// to `f32` (exporters differ, e.g. in int32 or float point labels, bool or logit masks).
#[derive(Debug, Clone, Copy)]
pub struct TensorSpec {
    /// Accepted names.
    pub names: &'static [&'static str],
    /// Dimensions.
    pub shape: &'static [Option<i64>],
    /// Whether a model may lack it (an input some exporters add, such as the original image
    /// size): then it is not fed.
    pub optional: bool,
}

/// The inputs and outputs a stage needs.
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
        let optional = if s.optional { " (optional)" } else { "" };
        format!("{} [{}]{optional}", s.names.join("|"), dims.join(", "))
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
            let ty = o
                .dtype()
                .tensor_type()
                .map_or(String::new(), |t| format!(" {t}"));
            format!("{}{ty} {dims}", o.name())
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

/// Element types a stage's `f32` values are converted to and from.
const CONVERTIBLE: [TensorElementType; 4] = [
    TensorElementType::Float32,
    TensorElementType::Int32,
    TensorElementType::Int64,
    TensorElementType::Bool,
];

/// A model's tensor that a spec resolved to: its name and element type.
#[derive(Debug, Clone)]
struct Bound {
    name: String,
    ty: TensorElementType,
}

/// The model's tensors for `specs`, in order (`None` for an optional one the model lacks);
/// `None` overall when a required one is missing or of an unusable type.
fn bind(outlets: &[Outlet], specs: &[TensorSpec]) -> Option<Vec<Option<Bound>>> {
    specs
        .iter()
        .map(|spec| match find(outlets, spec) {
            Some(o) => {
                let ty = o.dtype().tensor_type()?;
                CONVERTIBLE.contains(&ty).then(|| {
                    Some(Bound {
                        name: o.name().to_string(),
                        ty,
                    })
                })
            }
            None => spec.optional.then_some(None),
        })
        .collect()
}

/// `array` as a tensor of element type `ty` (integers and booleans from rounded values).
fn to_value(array: ArrayD<f32>, ty: TensorElementType) -> ort::Result<DynValue> {
    Ok(match ty {
        TensorElementType::Int32 => {
            Tensor::from_array(array.mapv(|x| x.round() as i32))?.into_dyn()
        }
        TensorElementType::Int64 => {
            Tensor::from_array(array.mapv(|x| x.round() as i64))?.into_dyn()
        }
        TensorElementType::Bool => Tensor::from_array(array.mapv(|x| x != 0.0))?.into_dyn(),
        _ => Tensor::from_array(array)?.into_dyn(),
    })
}

/// `value` (of element type `ty`) as `f32`; a boolean is +1 for true and −1 for false, so
/// that a thresholded mask reads like logits.
fn from_value(value: &DynValue, ty: TensorElementType) -> ort::Result<ArrayD<f32>> {
    Ok(match ty {
        TensorElementType::Int32 => value.try_extract_array::<i32>()?.mapv(|x| x as f32),
        TensorElementType::Int64 => value.try_extract_array::<i64>()?.mapv(|x| x as f32),
        TensorElementType::Bool => {
            value
                .try_extract_array::<bool>()?
                .mapv(|x| if x { 1.0 } else { -1.0 })
        }
        _ => value.try_extract_array::<f32>()?.to_owned(),
    })
}

/// A run's outputs, in the spec's order.
#[derive(Debug)]
pub struct Outputs(Vec<Option<ArrayD<f32>>>);

impl Outputs {
    /// The spec's `index`-th output, which is not optional (a session is only made from a
    /// model that has every required output).
    pub fn take(&mut self, index: usize) -> ArrayD<f32> {
        self.take_optional(index)
            .expect("a required output is bound at load")
    }

    /// The spec's `index`-th output; `None` for an optional one the model lacks.
    pub fn take_optional(&mut self, index: usize) -> Option<ArrayD<f32>> {
        self.0.get_mut(index).and_then(Option::take)
    }
}

/// Where a session's time went: making it, and running it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SessionTime {
    /// Loading, optimising and checking the model.
    pub load: Duration,
    /// Inside ONNX Runtime's runs (the tensors' conversion included).
    pub inference: Duration,
    /// Runs.
    pub runs: u32,
}

impl std::ops::Add for SessionTime {
    type Output = Self;

    fn add(self, other: Self) -> Self {
        Self {
            load: self.load + other.load,
            inference: self.inference + other.inference,
            runs: self.runs + other.runs,
        }
    }
}

/// A loaded model checked against its stage's [`ModelSpec`].
pub struct ModelSession {
    session: Session,
    path: PathBuf,
    inputs: Vec<Option<Bound>>,
    outputs: Vec<Option<Bound>>,
    time: SessionTime,
}

impl ModelSession {
    /// Loads `path` with `config` and checks it against `spec`.
    pub fn load(path: &Path, config: &RuntimeConfig, spec: &ModelSpec) -> Result<Self, ModelError> {
        let started = Instant::now();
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
            bind(session.inputs(), spec.inputs),
            bind(session.outputs(), spec.outputs),
        ) else {
            return Err(wrong(&session));
        };
        Ok(Self {
            session,
            path: path.to_path_buf(),
            inputs,
            outputs,
            time: SessionTime {
                load: started.elapsed(),
                ..SessionTime::default()
            },
        })
    }

    /// The time spent making and running it so far.
    pub fn time(&self) -> SessionTime {
        self.time
    }

    /// Whether the model has the spec's `index`-th input (an optional one may be missing).
    pub fn has_input(&self, index: usize) -> bool {
        self.inputs.get(index).is_some_and(Option::is_some)
    }

    /// Whether the model has the spec's `index`-th output (an optional one may be missing).
    pub fn has_output(&self, index: usize) -> bool {
        self.outputs.get(index).is_some_and(Option::is_some)
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the model on `inputs` (one per spec input, in the spec's order; those the model
    /// lacks are not fed, so any array stands in for them); returns the outputs.
    pub fn run(&mut self, inputs: Vec<ArrayD<f32>>) -> Result<Outputs, ModelError> {
        let started = Instant::now();
        let path = self.path.clone();
        let values = inputs
            .into_iter()
            .zip(&self.inputs)
            .filter_map(|(array, bound)| Some((array, bound.as_ref()?)))
            .map(|(array, bound)| {
                let value = to_value(array, bound.ty).map_err(|e| runtime(&path, e))?;
                Ok((bound.name.clone(), value))
            })
            .collect::<Result<Vec<_>, ModelError>>()?;
        let outputs = self.session.run(values).map_err(|e| runtime(&path, e))?;
        let arrays = self
            .outputs
            .iter()
            .map(|bound| {
                bound
                    .as_ref()
                    .map(|b| {
                        from_value(&outputs[b.name.as_str()], b.ty).map_err(|e| runtime(&path, e))
                    })
                    .transpose()
            })
            .collect::<Result<_, _>>()?;
        self.time.inference += started.elapsed();
        self.time.runs += 1;
        Ok(Outputs(arrays))
    }
}
