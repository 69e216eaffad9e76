//! Neural models through ONNX Runtime ([`runtime`]): sessions from config, checked against the
//! inputs and outputs each stage needs; frames as input tensors ([`image_tensor`]); dense
//! features and their correspondence ([`features`]); SAM2 ([`sam2`]); and the neural target
//! localiser they make ([`localizer`]).

pub mod features;
pub mod image_tensor;
pub mod localizer;
pub mod runtime;
pub mod sam2;
