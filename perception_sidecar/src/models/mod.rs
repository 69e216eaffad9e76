//! Neural models through ONNX Runtime ([`runtime`]): sessions from config, checked against the
//! inputs and outputs each stage needs; dense features and their correspondence ([`features`]).

pub mod features;
pub mod runtime;
