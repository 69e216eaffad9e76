//! Neural models through ONNX Runtime ([`runtime`]): sessions from config, checked against the
//! inputs and outputs each stage needs.

pub mod runtime;
