//! The alignment instrument of the method (the paper's f_align): from a keyframe view and a
//! live view of the target object to the camera motion `ΔT_cam` with `P ≈ ΔT_cam · P*`
//! (DESIGN.md), so that `T_O_cam(keyframe) = T_O_cam(live) · ΔT_cam`.

pub mod cloud;
pub mod components;
pub mod frame;
pub mod gicp;
pub mod localize;
pub mod localizer_choice;
pub mod neighbours;
pub mod pipeline;
pub mod planar;
pub mod ransac;
pub mod synthetic;

use std::path::{Path, PathBuf};

/// An alignment input or result that cannot be used; names the file when one is at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{message}", file.as_ref().map(|f| format!("{}: ", f.display())).unwrap_or_default())]
pub struct AlignError {
    /// The file at fault, if any.
    pub file: Option<PathBuf>,
    /// What is wrong.
    pub message: String,
}

impl AlignError {
    /// A problem with `file`.
    pub fn file(file: &Path, message: impl Into<String>) -> Self {
        Self {
            file: Some(file.to_path_buf()),
            message: message.into(),
        }
    }

    /// A problem not tied to one file.
    pub fn other(message: impl Into<String>) -> Self {
        Self {
            file: None,
            message: message.into(),
        }
    }
}

/// The share of `items` for which `hit` holds (0 of none).
pub(crate) fn share<T>(items: impl Iterator<Item = T>, hit: impl Fn(&T) -> bool) -> f64 {
    let (hits, n) = items.fold((0usize, 0usize), |(h, n), x| {
        (h + usize::from(hit(&x)), n + 1)
    });
    if n == 0 {
        0.0
    } else {
        hits as f64 / n as f64
    }
}
