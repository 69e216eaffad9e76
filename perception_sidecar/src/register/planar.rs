//! In-plane refinement for flat targets (a smudge, a coaster): GICP pins a flat target's
//! plane — its tilt and height — but hardly its position and turn within that plane, which
//! only its outline shows (every interior point slides along the plane at no cost). This
//! refines those three degrees of freedom by 2-D ICP of the two mask outlines in the plane.
//!
//! Only outline pixels whose outside neighbours are the support surface at about the same
//! depth count: where something nearer hides the target (the held cup over the coaster) the
//! mask's edge is an occlusion, not the target's outline. Likewise a hypothesis is judged
//! only on the outline that the other view could have seen: a live edge that falls where
//! the keyframe shows the held tool, or a keyframe edge beyond the live image, neither
//! matches nor fails to.

use kiddo::{KdTree, SquaredEuclidean};
use nalgebra::{
    Isometry3, Matrix3, Point3, Quaternion, Rotation2, Translation3, Unit, UnitQuaternion, Vector2,
    Vector3,
};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::field::{in_range, FieldError};
use osil_shared::frame::{Mask, RgbdFrame};
use serde::{Deserialize, Serialize};

use super::gicp::{covariance, smallest_eigenvector};
use crate::cloud::{valid_depth, DepthFilter, Sight, View, SIGHT_BORDER_PX as BORDER_PX};

/// An outline pixel's outside neighbours must lie within this of its depth (m).
const SURFACE_BAND_M: f64 = 0.012;
/// Fewest outline points, either side and matched, for a refinement.
const MIN_OUTLINE: usize = 40;
/// ICP iterations at most for the winning hypothesis, on all live outline points…
const MAX_ITERATIONS: usize = 40;
/// …and for each hypothesis, on about `HYPOTHESIS_POINTS` of them.
const HYPOTHESIS_ITERATIONS: usize = 30;
/// Live outline points each hypothesis is refined on.
const HYPOTHESIS_POINTS: usize = 200;
/// An outline point is matched within this of the other outline (m).
const MATCH_M: f64 = 0.003;
/// Correspondences farther than this many median distances are ignored…
const GATE_MEDIANS: f64 = 3.0;
/// …but never those nearer than this (m).
const MIN_GATE_M: f64 = 0.003;
/// A round outline lies within this of its circle (m)…
const ROUND_M: f64 = 0.002;
/// …which is no larger than this (m).
const MAX_ROUND_RADIUS_M: f64 = 0.3;
/// The ICP has converged when a step moves less than this (m or rad).
const STEP_TOLERANCE: f64 = 1e-6;

/// In-plane refinement settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanarParams {
    /// Refine flat targets in their plane by their outlines.
    pub enabled: bool,
    /// Largest in-plane shift accepted (m): beyond it the outlines disagree rather than align.
    pub max_shift_m: f64,
    /// Turns tried as ICP starting points (evenly spread over a full turn).
    pub hypotheses: usize,
    /// Hypotheses matching at least this share of the best one's match count as equally
    /// good, and the one nearest the expected turn wins: a square fits every quarter turn,
    /// and occlusion (the held tool hides part of either view) makes the match of each
    /// differ a little.
    pub equal_match: f64,
    /// Least share of the live outline the winner must match (within 3 mm).
    pub min_matched: f64,
    /// Least share of the keyframe outline a live view cut by the image border must match
    /// for its registration to count: less leaves a turn or shift unconstrained (one straight
    /// edge slides along itself), and the target is only centred in view instead.
    pub min_covered_when_cut: f64,
}

impl Default for PlanarParams {
    fn default() -> Self {
        Self {
            enabled: true,
            max_shift_m: 0.05,
            hypotheses: 12,
            equal_match: 0.8,
            min_matched: 0.5,
            min_covered_when_cut: 0.8,
        }
    }
}

/// The back-projected outline of `mask` (camera frame): object pixels with valid depth that
/// have a 4-neighbour outside the mask, every such neighbour on the surface around them.
fn outline_points(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    mask: &Mask,
    filter: &DepthFilter,
) -> Vec<Point3<f64>> {
    let (w, h) = (mask.width, mask.height);
    let mut out = Vec::new();
    for v in BORDER_PX..h.saturating_sub(BORDER_PX) {
        for u in BORDER_PX..w.saturating_sub(BORDER_PX) {
            if !mask.get(u, v) {
                continue;
            }
            let outside = [(u - 1, v), (u + 1, v), (u, v - 1), (u, v + 1)]
                .into_iter()
                .filter(|&(a, b)| !mask.get(a, b));
            let Some(z) = valid_depth(frame, camera, filter, u, v) else {
                continue;
            };
            let mut any = false;
            let on_surface = outside.into_iter().all(|(a, b)| {
                any = true;
                valid_depth(frame, camera, filter, a, b)
                    .is_some_and(|d| (d - z).abs() < SURFACE_BAND_M)
            });
            if any && on_surface {
                out.push(camera.back_project(f64::from(u), f64::from(v), z));
            }
        }
    }
    out
}

/// A flat target's keyframe outline in its plane, against which live outlines register.
pub struct PlanarOutline {
    /// The keyframe view, to tell which live edges it could have seen.
    keyframe: RgbdFrame,
    /// Its camera.
    camera: CameraIntrinsics,
    /// Which depth readings count.
    filter: DepthFilter,
    /// A point of the plane (the target's centroid, keyframe camera frame).
    origin: Vector3<f64>,
    /// The plane's normal.
    normal: Unit<Vector3<f64>>,
    /// In-plane axes, `axes[0] × axes[1] = normal`.
    axes: [Vector3<f64>; 2],
    /// The outline in plane coordinates.
    points: Vec<[f64; 2]>,
    /// Their tree.
    tree: KdTree<f64, 2>,
    /// The centre of a round outline (a coaster), which fits every turn about it.
    round: Option<Vector2<f64>>,
}

impl PlanarOutline {
    /// The outline of the keyframe's target `mask` in the plane of `surface` (the target's
    /// points); `None` when the outline is too short to register.
    pub fn new(
        frame: &RgbdFrame,
        camera: &CameraIntrinsics,
        mask: &Mask,
        surface: &[Point3<f64>],
        filter: &DepthFilter,
    ) -> Option<Self> {
        let outline = outline_points(frame, camera, mask, filter);
        if outline.len() < MIN_OUTLINE || surface.len() < 3 {
            return None;
        }
        let cov = covariance(surface.iter().map(|p| p.coords));
        let normal = Unit::new_normalize(smallest_eigenvector(&cov));
        let origin = surface.iter().map(|p| p.coords).sum::<Vector3<f64>>() / surface.len() as f64;
        let seed = if normal.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let first = normal.cross(&seed).normalize();
        let axes = [first, normal.cross(&first)];
        let mut outline_plane = Self {
            keyframe: frame.clone(),
            camera: *camera,
            filter: *filter,
            origin,
            normal,
            axes,
            points: Vec::new(),
            tree: KdTree::with_capacity(outline.len()),
            round: None,
        };
        outline_plane.points = outline.iter().map(|p| outline_plane.to_plane(p)).collect();
        outline_plane.round = round_centre(&outline_plane.points);
        for (i, p) in outline_plane.points.iter().enumerate() {
            outline_plane.tree.add(p, i as u64);
        }
        Some(outline_plane)
    }

    fn to_plane(&self, p: &Point3<f64>) -> [f64; 2] {
        let d = p.coords - self.origin;
        [self.axes[0].dot(&d), self.axes[1].dot(&d)]
    }

    /// The in-plane correction (an isometry of the keyframe camera frame) that brings the
    /// `live` outline — already mapped into the keyframe frame by the 3-D fit — onto the
    /// keyframe's: a turn about the plane's normal and a shift along it. The 3-D fit cannot
    /// tell a flat target's turn, so ICP starts from `params.hypotheses` turns about the live
    /// outline's centre; of those matching about as well as the best (`params.equal_match`)
    /// the one wins whose turn together with the 3-D fit `prior` is nearest the `expected`
    /// live → keyframe rotation (see [`Prior::expected_rotation`]). `None` when too few
    /// points match, the winner matches too little of the outline or shifts too far (the
    /// outlines then disagree rather than align).
    ///
    /// [`Prior::expected_rotation`]: super::robust::Prior::expected_rotation
    pub fn refine(
        &self,
        view: &View,
        mask: &Mask,
        prior: &Isometry3<f64>,
        expected: &UnitQuaternion<f64>,
        params: &PlanarParams,
    ) -> Option<PlanarFit> {
        let live: Vec<Vector2<f64>> = outline_points(view.frame, view.camera, mask, view.filter)
            .iter()
            .map(|p| Vector2::from(self.to_plane(&(prior * p))))
            .collect();
        if live.len() < MIN_OUTLINE {
            return None;
        }
        let best = self.best_start(&live, prior, expected, params)?;
        let mut fit = self.icp(&live, best, MAX_ITERATIONS)?;
        if let Some(centre) = self.round {
            fit = self.nearest_turn(fit, centre, prior, expected);
        }
        if self.matched_fraction(&live, &fit) < params.min_matched
            || fit.shift.norm() > params.max_shift_m
        {
            return None;
        }
        let correction = self.correction(&fit);
        let to_live = (correction * prior).inverse();
        Some(PlanarFit {
            correction,
            keyframe_covered: self.covered_fraction(&live, &fit, view, &to_live),
        })
    }

    /// The hypotheses' winner (see [`Self::refine`]): ICP on about `HYPOTHESIS_POINTS` of the
    /// `live` outline from turns about its centre, of those matching about as well as the best
    /// the one nearest `expected`.
    fn best_start(
        &self,
        live: &[Vector2<f64>],
        prior: &Isometry3<f64>,
        expected: &UnitQuaternion<f64>,
        params: &PlanarParams,
    ) -> Option<Rigid2> {
        let pivot = live.iter().sum::<Vector2<f64>>() / live.len() as f64;
        let sparse: Vec<Vector2<f64>> = live
            .iter()
            .step_by((live.len() / HYPOTHESIS_POINTS).max(1))
            .copied()
            .collect();
        // A round outline fits every turn: one start does.
        let starts = if self.round.is_some() {
            1
        } else {
            params.hypotheses.max(1)
        };
        let hypotheses: Vec<(Rigid2, f64, f64)> = (0..starts)
            .filter_map(|h| {
                let turn = std::f64::consts::TAU * h as f64 / starts as f64;
                let fit = self.icp(
                    &sparse,
                    Rigid2::turn_about(pivot, turn),
                    HYPOTHESIS_ITERATIONS,
                )?;
                let turn_off = (self.correction(&fit) * prior).rotation.angle_to(expected);
                Some((fit, self.matched_fraction(&sparse, &fit), turn_off))
            })
            .collect();
        let top = hypotheses.iter().map(|h| h.1).fold(0.0, f64::max);
        hypotheses
            .iter()
            .filter(|h| h.1 >= params.equal_match * top)
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|h| h.0)
    }

    /// `fit` turned about `centre` so that, with `prior`, its rotation is nearest `expected`:
    /// the free turn of a round outline. With `q` the total rotation and `e` the expected
    /// one, a further turn θ about the normal `n` (quaternion `(0, n)`) leaves
    /// `e⁻¹·(cos(θ/2) + sin(θ/2)·(0, n))·q` the scalar part `cos(θ/2)·A + sin(θ/2)·B` with
    /// `A = scalar(e⁻¹·q)`, `B = scalar(e⁻¹·(0, n)·q)`, largest at `θ = 2·atan2(B, A)`.
    fn nearest_turn(
        &self,
        fit: Rigid2,
        centre: Vector2<f64>,
        prior: &Isometry3<f64>,
        expected: &UnitQuaternion<f64>,
    ) -> Rigid2 {
        let q = (self.correction(&fit) * prior).rotation.into_inner();
        let e_inv = expected.inverse().into_inner();
        let n = Quaternion::from_imag(self.normal.into_inner());
        let a = (e_inv * q).w;
        let b = (e_inv * n * q).w;
        let turn = 2.0 * b.atan2(a);
        Rigid2::turn_about(centre, turn).after(&fit)
    }

    /// The plane point with coordinates `x`, in the keyframe camera frame.
    fn lift(&self, x: &Vector2<f64>) -> Point3<f64> {
        Point3::from(self.origin + self.axes[0] * x.x + self.axes[1] * x.y)
    }

    /// `fit` as an isometry of the keyframe camera frame.
    fn correction(&self, fit: &Rigid2) -> Isometry3<f64> {
        let along = self.axes[0] * fit.shift.x + self.axes[1] * fit.shift.y;
        Translation3::from(self.origin + along)
            * UnitQuaternion::from_axis_angle(&self.normal, fit.turn)
            * Translation3::from(-self.origin)
    }

    /// Share of the keyframe outline within `MATCH_M` of the `live` outline moved by `fit`,
    /// of the part that the live view (`to_live` maps the keyframe frame into it) could see.
    fn covered_fraction(
        &self,
        live: &[Vector2<f64>],
        fit: &Rigid2,
        view: &View,
        to_live: &Isometry3<f64>,
    ) -> f64 {
        let mut moved: KdTree<f64, 2> = KdTree::with_capacity(live.len());
        for (i, p) in live.iter().enumerate() {
            let p = fit.apply(p);
            moved.add(&[p.x, p.y], i as u64);
        }
        let visible = self.points.iter().filter(|q| {
            let at = to_live * self.lift(&Vector2::new(q[0], q[1]));
            view.sight(&at, SURFACE_BAND_M) == Sight::Seen
        });
        share(visible, |q| {
            moved.nearest_one::<SquaredEuclidean>(q).distance <= MATCH_M * MATCH_M
        })
    }

    /// The keyframe outline point nearest `p` and its distance.
    fn nearest(&self, p: &Vector2<f64>) -> (Vector2<f64>, f64) {
        let near = self.tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y]);
        let q = self.points[near.item as usize];
        (Vector2::new(q[0], q[1]), near.distance.sqrt())
    }

    /// Share of `live` that `fit` brings within `MATCH_M` of the keyframe outline, of the
    /// part that lands where the keyframe could have seen it.
    fn matched_fraction(&self, live: &[Vector2<f64>], fit: &Rigid2) -> f64 {
        let keyframe = View {
            frame: &self.keyframe,
            camera: &self.camera,
            filter: &self.filter,
        };
        let visible = live
            .iter()
            .map(|p| fit.apply(p))
            .filter(|p| keyframe.sight(&self.lift(p), SURFACE_BAND_M) == Sight::Seen);
        share(visible, |p| self.nearest(p).1 <= MATCH_M)
    }

    /// Trimmed point-to-point ICP of `live` onto the keyframe outline from `start`.
    fn icp(&self, live: &[Vector2<f64>], start: Rigid2, iterations: usize) -> Option<Rigid2> {
        let mut fit = start;
        for _ in 0..iterations {
            let pairs: Vec<(Vector2<f64>, Vector2<f64>, f64)> = live
                .iter()
                .map(|p| {
                    let moved = fit.apply(p);
                    let (q, d) = self.nearest(&moved);
                    (moved, q, d)
                })
                .collect();
            let mut distances: Vec<f64> = pairs.iter().map(|p| p.2).collect();
            let mid = distances.len() / 2;
            let median = *distances.select_nth_unstable_by(mid, f64::total_cmp).1;
            let gate = (GATE_MEDIANS * median).max(MIN_GATE_M);
            let kept: Vec<_> = pairs.iter().filter(|p| p.2 <= gate).collect();
            if kept.len() < MIN_OUTLINE.min(live.len()) {
                return None;
            }
            let n = kept.len() as f64;
            let a_mean = kept.iter().map(|p| p.0).sum::<Vector2<f64>>() / n;
            let b_mean = kept.iter().map(|p| p.1).sum::<Vector2<f64>>() / n;
            let (mut sin, mut cos) = (0.0, 0.0);
            for (a, b, _) in &kept {
                let (a, b) = (a - a_mean, b - b_mean);
                sin += a.x * b.y - a.y * b.x;
                cos += a.x * b.x + a.y * b.y;
            }
            let step = Rigid2::turn_about(a_mean, sin.atan2(cos)).then_shift(b_mean - a_mean);
            fit = step.after(&fit);
            if step.turn.abs() < STEP_TOLERANCE && step.shift.norm() < STEP_TOLERANCE {
                break;
            }
        }
        Some(fit)
    }
}

/// The centre of a round outline: the least-squares circle through `points` (Kåsa's fit:
/// `x² + y² + D·x + E·y + F = 0` is linear in D, E, F) when 95 % of them lie within
/// `ROUND_M` of it and it is no larger than `MAX_ROUND_RADIUS_M` (a straight edge fits a
/// huge circle).
fn round_centre(points: &[[f64; 2]]) -> Option<Vector2<f64>> {
    let (mut a, mut b) = (Matrix3::zeros(), Vector3::zeros());
    for p in points {
        let row = Vector3::new(p[0], p[1], 1.0);
        a += row * row.transpose();
        b -= row * (p[0] * p[0] + p[1] * p[1]);
    }
    let solution = a.cholesky()?.solve(&b);
    let centre = Vector2::new(-solution.x / 2.0, -solution.y / 2.0);
    let radius = (centre.norm_squared() - solution.z).max(0.0).sqrt();
    if radius > MAX_ROUND_RADIUS_M {
        return None;
    }
    let mut residuals: Vec<f64> = points
        .iter()
        .map(|p| ((Vector2::new(p[0], p[1]) - centre).norm() - radius).abs())
        .collect();
    let at = (residuals.len() * 95 / 100).min(residuals.len().saturating_sub(1));
    let tail = *residuals.select_nth_unstable_by(at, f64::total_cmp).1;
    (tail <= ROUND_M).then_some(centre)
}

/// A flat target's in-plane registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarFit {
    /// The correction, an isometry of the keyframe camera frame applied after the 3-D fit.
    pub correction: Isometry3<f64>,
    /// Share of the keyframe outline the moved live outline matches.
    pub keyframe_covered: f64,
}

/// A rigid motion of the plane, `p ↦ R(turn)·p + shift`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Rigid2 {
    /// Radians, in (−π, π].
    turn: f64,
    shift: Vector2<f64>,
}

impl Rigid2 {
    /// A turn by `turn` about `pivot`.
    fn turn_about(pivot: Vector2<f64>, turn: f64) -> Self {
        Self {
            turn,
            shift: pivot - Rotation2::new(turn) * pivot,
        }
        .normalised()
    }

    /// This motion followed by a shift.
    fn then_shift(self, by: Vector2<f64>) -> Self {
        Self {
            shift: self.shift + by,
            ..self
        }
    }

    fn apply(&self, p: &Vector2<f64>) -> Vector2<f64> {
        Rotation2::new(self.turn) * p + self.shift
    }

    /// `self ∘ first`: `first`, then this motion.
    fn after(&self, first: &Rigid2) -> Self {
        Self {
            turn: self.turn + first.turn,
            shift: Rotation2::new(self.turn) * first.shift + self.shift,
        }
        .normalised()
    }

    fn normalised(self) -> Self {
        let turn = (self.turn + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        Self { turn, ..self }
    }
}

impl PlanarParams {
    /// A hypothesis count, a shift limit and shares that make sense.
    pub(crate) fn check(&self) -> Result<(), FieldError> {
        if !(1..=72).contains(&self.hypotheses) {
            let problem = format!("must be 1–72, got {}", self.hypotheses);
            return Err(FieldError::new("hypotheses", problem));
        }
        in_range("max_shift_m", self.max_shift_m, 1e-4, 1.0, " m")?;
        for (field, v) in [
            ("equal_match", self.equal_match),
            ("min_matched", self.min_matched),
            ("min_covered_when_cut", self.min_covered_when_cut),
        ] {
            if !(0.0..=1.0).contains(&v) {
                let problem = format!("must be a share in [0, 1], got {v}");
                return Err(FieldError::new(field, problem));
            }
        }
        Ok(())
    }
}

/// The share of `items` for which `hit` holds (0 of none).
fn share<T>(items: impl Iterator<Item = T>, hit: impl Fn(&T) -> bool) -> f64 {
    let (hits, n) = items.fold((0usize, 0usize), |(h, n), x| {
        (h + usize::from(hit(&x)), n + 1)
    });
    if n == 0 {
        0.0
    } else {
        hits as f64 / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outline(f: impl Fn(f64) -> [f64; 2]) -> Vec<[f64; 2]> {
        (0..400).map(|i| f(f64::from(i) / 400.0)).collect()
    }

    #[test]
    fn a_circle_is_round_and_a_square_or_an_edge_is_not() {
        let circle = outline(|t| {
            let a = t * std::f64::consts::TAU;
            [0.02 + 0.05 * a.cos(), -0.01 + 0.05 * a.sin()]
        });
        let centre = round_centre(&circle).expect("round");
        assert!(
            (centre - Vector2::new(0.02, -0.01)).norm() < 1e-6,
            "{centre}"
        );
        // A quarter of the circle (the rest hidden) still shows its centre.
        assert!(round_centre(&circle[..100]).is_some());
        let square = outline(|t| {
            let (side, s) = ((t * 4.0) as usize, (t * 4.0).fract() * 0.12 - 0.06);
            [[s, -0.06], [0.06, s], [-s, 0.06], [-0.06, -s]][side]
        });
        assert_eq!(round_centre(&square), None);
        let edge = outline(|t| [t * 0.1, 0.0]);
        assert_eq!(round_centre(&edge), None);
    }

    #[test]
    fn rigid_motions_compose_like_the_maps_they_are() {
        let a = Rigid2::turn_about(Vector2::new(0.1, 0.0), 0.4).then_shift(Vector2::new(0.0, 0.02));
        let b = Rigid2::turn_about(Vector2::new(-0.03, 0.05), 3.0);
        let p = Vector2::new(0.07, -0.02);
        let composed = b.after(&a);
        assert!((composed.apply(&p) - b.apply(&a.apply(&p))).norm() < 1e-12);
        assert!(composed.turn.abs() <= std::f64::consts::PI);
    }
}
