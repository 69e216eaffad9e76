//! Robust alignment around GICP. The paper applies RANSAC "to improve robustness"; this
//! stage keeps its hypothesise-and-verify shape but not its random minimal samples: the
//! hypotheses are a deterministic scan of turns about the optical axis, each refined by GICP
//! on a random subsample and verified on others (the config section keeps the paper's name,
//! `[ransac]`).
//!
//! Scheme: hypotheses start from the offset between the two clouds' robust (per-axis median)
//! centres, turned about the vertical (without one, the camera's optical axis, which a wrist
//! camera looking down sees as the vertical) through the keyframe centre by
//! `360°/hypotheses` steps (objects on a table turn about the vertical). Each hypothesis is
//! refined by GICP on a random subsample of the live points and scored on others by inlier
//! fraction, less a penalty per radian of rotation away from the expected one (symmetric
//! objects fit several turns about equally well: the turn nearest what the caller expects is
//! the likelier — without a guess, the smallest turn, since the arm approaches the keyframe
//! in small steps); the winner is refined on all points and finally re-fitted with
//! correspondences limited to a few inlier distances, so outliers no longer pull on it.
//!
//! A caller that knows more passes a [`Prior`]:
//! - a guess of the answer (the ALIGN loop's last estimate carried along the arm's motion
//!   since): one more hypothesis, refined and scored like the turns, and the rotation the
//!   penalty is measured from. A target seen partly hidden (a held object in front of it) has
//!   clouds whose centres differ, and a centre-offset start can then settle in a wrong basin
//!   that still fits a quarter of the points; the guess starts in the right one;
//! - without a guess, the turn expected (before the ALIGN loop's first estimate, the target
//!   as the demonstration saw it): the rotation the penalty is measured from, not a start (a
//!   flat target moved 10 cm since would start, and stay, 10 cm off in its own plane). Of a
//!   box's two turns that fit, the one nearer the demonstration's is the one the arm can
//!   follow through the subtask as the demonstration did (the other can take the wrist past
//!   its last joint's limit);
//! - the vertical in both camera frames (from the arm's poses): a target resting on the table
//!   moved only in the table's plane, so the starts are tilted to bring the live vertical
//!   onto the keyframe's and turned about the vertical rather than the optical axis. Where
//!   the target's shape cannot show a direction (a lying cylinder's roll), GICP keeps the
//!   start's (`gicp::degeneracy`), and this makes that the table's.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use osil_shared::field::{count_in_range, in_range, FieldError};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::gicp::{align, score_near, GicpParams, PreparedCloud};

/// Robust-alignment settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustParams {
    /// Run the hypothesise-and-verify stage (off: one GICP from the centre offset).
    pub enabled: bool,
    /// Turns about the optical axis tried as starting points.
    pub hypotheses: usize,
    /// Live points each hypothesis is refined on.
    pub subsample: usize,
    /// GICP iterations per hypothesis.
    pub hypothesis_iterations: usize,
    /// Inlier fraction a hypothesis loses per radian of rotation when they are compared.
    pub rotation_penalty_per_rad: f64,
    /// Seed of the subsampling.
    pub seed: u64,
}

impl Default for RobustParams {
    fn default() -> Self {
        Self {
            enabled: true,
            hypotheses: 6,
            subsample: 300,
            hypothesis_iterations: 8,
            rotation_penalty_per_rad: 0.1,
            seed: 11,
        }
    }
}

impl RobustParams {
    /// Hypothesis counts and sizes the scan can run, a penalty that is a number.
    pub(crate) fn check(&self) -> Result<(), FieldError> {
        count_in_range("hypotheses", self.hypotheses, 1, 72)?;
        count_in_range("subsample", self.subsample, 30, 100_000)?;
        count_in_range("hypothesis_iterations", self.hypothesis_iterations, 1, 1000)?;
        in_range(
            "rotation_penalty_per_rad",
            self.rotation_penalty_per_rad,
            0.0,
            10.0,
            "",
        )
    }
}

/// What the caller knows about the answer before registering (nothing, by default).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Prior {
    /// A guess of the live → keyframe transform.
    pub live_to_keyframe: Option<Isometry3<f64>>,
    /// The vertical (unit, up) in the live and in the keyframe camera frame.
    pub up: Option<(Vector3<f64>, Vector3<f64>)>,
    /// The live → keyframe rotation expected where there is no guess (the target as the
    /// demonstration saw it).
    pub expected_turn: Option<UnitQuaternion<f64>>,
}

impl Prior {
    /// The live → keyframe rotation expected before registering: the guess's, else the
    /// expected turn, else none (the identity). Of turns that fit about equally well (a
    /// symmetric object), the one nearest this is taken.
    pub fn expected_rotation(&self) -> UnitQuaternion<f64> {
        self.live_to_keyframe
            .map(|guess| guess.rotation)
            .or(self.expected_turn)
            .unwrap_or_else(UnitQuaternion::identity)
    }
}

/// A robust alignment of the live cloud onto the keyframe cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobustResult {
    /// Maps live points into the keyframe camera frame.
    pub live_to_keyframe: Isometry3<f64>,
    /// Fraction of live points within the inlier distance of the keyframe cloud.
    pub fitness: f64,
    /// RMSE of the inliers (m).
    pub rmse_m: f64,
    /// GICP iterations, all stages together.
    pub iterations: usize,
    /// Whether the final GICP converged.
    pub converged: bool,
}

/// Inlier fraction of `transform` on the live points in `indices`.
fn score_subset(
    live: &PreparedCloud,
    keyframe: &PreparedCloud,
    transform: &Isometry3<f64>,
    inlier_m: f64,
    indices: &[usize],
) -> f64 {
    let limit = inlier_m * inlier_m;
    let inliers = indices
        .iter()
        .filter(|&&i| {
            keyframe
                .nearest(&(transform * nalgebra::Point3::from(live.point(i))).coords)
                .1
                <= limit
        })
        .count();
    inliers as f64 / indices.len().max(1) as f64
}

fn median_centre(cloud: &PreparedCloud) -> Vector3<f64> {
    let mut axes: [Vec<f64>; 3] = Default::default();
    for i in 0..cloud.len() {
        let p = cloud.point(i);
        for (a, axis) in axes.iter_mut().enumerate() {
            axis.push(p[a]);
        }
    }
    Vector3::from_fn(|a, _| {
        let v = &mut axes[a];
        let mid = v.len() / 2;
        *v.select_nth_unstable_by(mid, f64::total_cmp).1
    })
}

/// The starts' geometry: the two clouds' robust centres and how a start tilts and turns.
struct Starts {
    c_live: Vector3<f64>,
    c_key: Vector3<f64>,
    /// Brings the live vertical onto the keyframe's (identity without one).
    tilt: UnitQuaternion<f64>,
    /// What the starts turn about: the vertical in the keyframe frame, else the optical axis.
    axis: Unit<Vector3<f64>>,
    /// The vertical in the live frame, when known.
    up_live: Option<Vector3<f64>>,
}

impl Starts {
    fn new(live: &PreparedCloud, keyframe: &PreparedCloud, prior: &Prior) -> Self {
        let (tilt, axis) = match prior.up {
            Some((up_live, up_key)) => (
                UnitQuaternion::rotation_between(&up_live, &up_key)
                    .unwrap_or_else(UnitQuaternion::identity),
                Unit::new_normalize(up_key),
            ),
            None => (UnitQuaternion::identity(), Vector3::z_axis()),
        };
        Self {
            c_live: median_centre(live),
            c_key: median_centre(keyframe),
            tilt,
            axis,
            up_live: prior.up.map(|(live, _)| live),
        }
    }

    /// The start turned by `angle`: the live centre onto the keyframe's, tilted, turned about
    /// the axis through the keyframe centre.
    fn turned(&self, angle: f64) -> Isometry3<f64> {
        Translation3::from(self.c_key)
            * UnitQuaternion::from_axis_angle(&self.axis, angle)
            * self.tilt
            * Translation3::from(-self.c_live)
    }
}

/// Aligns `live` onto `keyframe` robustly: the best of the turned starts and the prior's
/// guess when the stage is on, else the guess or the unturned start; then GICP on all points,
/// then a refit with correspondences held to a few inlier distances.
pub fn align_robust(
    live: &PreparedCloud,
    keyframe: &PreparedCloud,
    gicp: &GicpParams,
    params: &RobustParams,
    prior: &Prior,
) -> RobustResult {
    let starts = Starts::new(live, keyframe, prior);
    let mut iterations = 0;
    let guess = prior.live_to_keyframe.as_ref();
    let mut best = guess.copied().unwrap_or_else(|| starts.turned(0.0));
    if params.enabled && (params.hypotheses > 1 || guess.is_some()) {
        let expected = prior.expected_rotation();
        let (start, spent) = best_start(live, keyframe, &starts, guess, &expected, gicp, params);
        best = start.unwrap_or(best);
        iterations += spent;
    }
    let up_live = starts.up_live.as_ref();
    let full = align(live, keyframe, &best, gicp, None, None, up_live);
    iterations += full.iterations;
    let tight = GicpParams {
        max_correspondence_m: (3.0 * gicp.inlier_m).min(gicp.max_correspondence_m),
        ..*gicp
    };
    let refit = align(
        live,
        keyframe,
        &full.t_target_source,
        &tight,
        None,
        Some(&full.matches),
        up_live,
    );
    iterations += refit.iterations;
    let (fitness, rmse_m) = score_near(
        live,
        keyframe,
        &refit.t_target_source,
        gicp.inlier_m,
        &refit.matches,
    );
    RobustResult {
        live_to_keyframe: refit.t_target_source,
        fitness,
        rmse_m,
        iterations,
        converged: refit.converged,
    }
}

/// The hypotheses: the start turned by `360°/hypotheses` steps, and `guess`; each refined by
/// a short GICP on a random subsample and scored on other points; returns the best (its
/// inlier share less the penalty on its rotation away from `expected`) and the GICP
/// iterations spent.
fn best_start(
    live: &PreparedCloud,
    keyframe: &PreparedCloud,
    starts: &Starts,
    guess: Option<&Isometry3<f64>>,
    expected: &UnitQuaternion<f64>,
    gicp: &GicpParams,
    params: &RobustParams,
) -> (Option<Isometry3<f64>>, usize) {
    let mut rng = SmallRng::seed_from_u64(params.seed);
    let mut draw = |n: usize| -> Vec<usize> {
        (0..n.min(live.len()))
            .map(|_| rng.random_range(0..live.len()))
            .collect()
    };
    let subset = draw(params.subsample);
    // Hypotheses are scored on other live points than they were refined on.
    let check = draw(2 * params.subsample);
    let quick = GicpParams {
        max_iterations: params.hypothesis_iterations,
        ..*gicp
    };
    let mut iterations = 0;
    let turns = (0..params.hypotheses)
        .map(|h| starts.turned(std::f64::consts::TAU * h as f64 / params.hypotheses as f64));
    let mut scored = Vec::with_capacity(params.hypotheses + 1);
    for init in turns.chain(guess.copied()) {
        let r = align(
            live,
            keyframe,
            &init,
            &quick,
            Some(&subset),
            None,
            starts.up_live.as_ref(),
        );
        iterations += r.iterations;
        scored.push((
            score_subset(live, keyframe, &r.t_target_source, gicp.inlier_m, &check),
            r.t_target_source,
        ));
    }
    // Symmetric objects (cubes, cylinders) fit several turns about equally well: the one
    // nearest the expected turn is the likelier.
    let merit = |s: &(f64, Isometry3<f64>)| {
        s.0 - params.rotation_penalty_per_rad * s.1.rotation.angle_to(expected)
    };
    let best = scored
        .iter()
        .max_by(|a, b| merit(a).total_cmp(&merit(b)))
        .map(|s| s.1);
    (best, iterations)
}
