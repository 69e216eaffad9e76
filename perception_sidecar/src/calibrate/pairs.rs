//! Every view of a calibration registered against every other, not only against the first:
//! with the first view as the only reference, its own sensor noise enters every camera motion
//! `B_i` alike and does not average out over the views; registering each pair `(i, j)`
//! directly gives `B_ij` measurements whose errors share no single view, and the refinement
//! over all of them ([`super::solve::refine_measured`]) averages every view's noise down.

use std::path::PathBuf;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::{Mask, RgbdFrame};

use super::solve::Motion;
use crate::align::pipeline::{align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior};

/// One view, ready to be registered against and to register.
pub struct PairView<'f> {
    /// Its frame.
    pub frame: &'f RgbdFrame,
    /// The object in it.
    pub mask: Mask,
    /// The object's cloud, prepared as a registration's reference.
    pub keyframe: PreparedKeyframe,
    /// The hand's motion from the first view to it, `T_O_ee(0)⁻¹·T_O_ee(i)`.
    pub a: Isometry3<f64>,
}

/// Each pair `(i, j)`, `i < j`, of `views` registered, view `j` against view `i`, from the
/// camera motion that the hands' and `x`, a hand-eye transform the views agree on, predict
/// (no scan of turned starts: the prediction is within a registration's reach): the pairs'
/// motions `A_ij = A_i⁻¹·A_j`, `B_ij`, and how many pairs could not be registered.
pub fn register_pairs(
    views: &[PairView],
    camera: &CameraIntrinsics,
    x: &Isometry3<f64>,
    align: &AlignConfig,
) -> (Vec<Motion>, usize) {
    let mut align = align.clone();
    align.robust.enabled = false;
    let mut motions = Vec::new();
    let mut failed = 0;
    for (i, from) in views.iter().enumerate() {
        for (j, to) in views.iter().enumerate().skip(i + 1) {
            let a = from.a.inverse() * to.a;
            let prior = Prior {
                live_to_keyframe: Some(x.inverse() * a * x),
                up: None,
                expected_turn: None,
            };
            let what = PathBuf::from(format!("views {i} and {j}"));
            match align_live(
                &from.keyframe,
                to.frame,
                camera,
                LiveTarget::Mask(&to.mask),
                &prior,
                &align,
                &what,
            ) {
                Ok(alignment) => motions.push(Motion {
                    a,
                    b: alignment.delta_cam.inverse(),
                }),
                Err(_) => failed += 1,
            }
        }
    }
    (motions, failed)
}
