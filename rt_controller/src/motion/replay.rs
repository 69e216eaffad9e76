//! Replay of a demonstrated control sequence: relative motions `ΔT_j = T_j⁻¹·T_{j+1}` with
//! gripper widths and demo timing, executed from whatever pose the arm is in.
//!
//! A [`ReplayPlan`] is built off the real-time thread (it allocates): it composes the relative
//! motions, stretches every segment the demo moved faster than [`REPLAY_SPEED_FRACTION`] of the
//! velocity limits allow, then every stretch of it that sped up, slowed down, turned or
//! reversed harder than [`REPLAY_ACCELERATION_FRACTION`] of the acceleration limits allow, on
//! the side where slowing lessens the change (a person's quick tap on a button: a tracker that
//! cannot follow such a reversal cuts it short, and the press never reaches the bottom), and
//! turns the width signal into gripper events (a change from one
//! plateau to the next). A [`ReplayCursor`] then samples it once per cycle without allocating.

use nalgebra::{Isometry3, Translation3, Vector3};
use osil_shared::config::WorkspaceBox;
use osil_shared::demo::DemoSample;
use osil_shared::limits::CartesianLimits;

use super::generator::per_axis;

/// Fraction of the generator's per-axis velocity bounds ([`per_axis`]) the replay's reference
/// may use; the rest is headroom for the tracker to absorb the demo's speed changes.
pub const REPLAY_SPEED_FRACTION: f64 = 0.8;
/// Fraction of the generator's per-axis acceleration bounds the replay's reference may use, as
/// measured over [`ACCELERATION_WINDOW_S`]: the rest is headroom for the peaks within the window
/// and for the tracker's own catching up.
pub const REPLAY_ACCELERATION_FRACTION: f64 = 0.5;
/// The span of demo time an acceleration is measured over (s): long enough that a hand's
/// tremor (5–10 Hz, a fraction of a millimetre) averages out, short enough to see a tap.
pub const ACCELERATION_WINDOW_S: f64 = 0.1;
/// Most passes of the acceleration stretch (each stretch changes its neighbours' timing).
const ACCELERATION_PASSES: usize = 8;
/// Shortest segment duration after scaling (s).
const MIN_SEGMENT_S: f64 = 1e-4;
/// Width change per sample that counts as the gripper moving (m).
const GRIPPER_MOTION_THRESHOLD_M: f64 = 5e-4;
/// Most segments the cursor skips in one call (keeps every cycle bounded).
const MAX_SEGMENTS_PER_SAMPLE: usize = 64;

/// One relative motion of a demonstration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayStep {
    /// Demo time from the previous waypoint to this one (s).
    pub dt_s: f64,
    /// `ΔT_j = T_j⁻¹·T_{j+1}`: the motion in the previous waypoint's frame.
    pub delta: Isometry3<f64>,
    /// Gripper width at the end of the step (m).
    pub gripper_width_m: f64,
}

/// A change of gripper width the replay asks for when it reaches a waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperEvent {
    /// The waypoint at which the demo's gripper started to move.
    pub waypoint: usize,
    /// The width the demo's gripper came to rest at (m).
    pub target_width_m: f64,
    /// True when the gripper closes (a grasp), false when it opens.
    pub closing: bool,
}

/// Why a replay cannot be built or executed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// No motion at all.
    #[error("the replay has no steps")]
    Empty,
    /// A step's duration is negative or not finite.
    #[error("step {0} has an invalid duration {1}")]
    BadDuration(usize, f64),
    /// Executed from the given start, the replay leaves the workspace.
    #[error("waypoint {waypoint} would put the TCP at {position:?}, outside the workspace")]
    LeavesWorkspace {
        /// The first offending waypoint.
        waypoint: usize,
        /// Where the TCP would be (m, base frame).
        position: [f64; 3],
    },
}

/// A replay ready for execution: waypoints relative to the start, time-scaled.
#[derive(Debug, Clone)]
pub struct ReplayPlan {
    /// `D_j = ΔT_0·…·ΔT_{j−1}`: waypoint j relative to the start pose (D_0 = I).
    relative: Vec<Isometry3<f64>>,
    /// Scaled time of each waypoint (s), starting at 0.
    times: Vec<f64>,
    events: Vec<GripperEvent>,
    demo_duration_s: f64,
}

impl ReplayPlan {
    /// Builds a plan from relative steps, starting with the gripper at `initial_width_m`.
    pub fn new(
        steps: &[ReplayStep],
        initial_width_m: f64,
        limits: &CartesianLimits,
    ) -> Result<Self, ReplayError> {
        if steps.is_empty() {
            return Err(ReplayError::Empty);
        }
        // The generator follows each axis within its per-axis bound; a step's motion along
        // whatever axis the start pose turns it onto is at most its norm.
        let limits = &per_axis(limits);
        let v_max = limits.translation.velocity * REPLAY_SPEED_FRACTION;
        let w_max = limits.rotation.velocity * REPLAY_SPEED_FRACTION;
        let mut relative = Vec::with_capacity(steps.len() + 1);
        let mut durations = Vec::with_capacity(steps.len());
        let mut widths = Vec::with_capacity(steps.len() + 1);
        relative.push(Isometry3::identity());
        widths.push(initial_width_m);
        let mut demo_duration_s = 0.0;
        for (i, step) in steps.iter().enumerate() {
            if !(step.dt_s.is_finite() && step.dt_s >= 0.0) {
                return Err(ReplayError::BadDuration(i, step.dt_s));
            }
            demo_duration_s += step.dt_s;
            let needed = (step.delta.translation.vector.norm() / v_max)
                .max(step.delta.rotation.angle() / w_max);
            durations.push(step.dt_s.max(needed).max(MIN_SEGMENT_S));
            let last = relative[relative.len() - 1];
            relative.push(last * step.delta);
            widths.push(step.gripper_width_m);
        }
        ease_accelerations(&relative, &mut durations, limits);
        let mut times = Vec::with_capacity(relative.len());
        times.push(0.0);
        for dt in &durations {
            times.push(times[times.len() - 1] + dt);
        }
        let events = gripper_events(&widths);
        Ok(Self {
            relative,
            times,
            events,
            demo_duration_s,
        })
    }

    /// Builds a plan from absolute demo samples (`trajectory.csv`): `ΔT_j = T_j⁻¹·T_{j+1}`.
    pub fn from_samples(
        samples: &[DemoSample],
        limits: &CartesianLimits,
    ) -> Result<Self, ReplayError> {
        let steps: Vec<ReplayStep> = samples
            .windows(2)
            .map(|w| ReplayStep {
                dt_s: w[1].t_s - w[0].t_s,
                delta: w[0].pose.inverse() * w[1].pose,
                gripper_width_m: w[1].gripper_width_m,
            })
            .collect();
        let initial = samples.first().map_or(0.0, |s| s.gripper_width_m);
        Self::new(&steps, initial, limits)
    }

    /// A horizontal circle of `radius_m` started at its leftmost point, one turn per
    /// `period_s`, for `seconds`: the `profile` command's motion, which keeps the tracker busy
    /// every cycle.
    pub fn circle(
        radius_m: f64,
        period_s: f64,
        seconds: f64,
        limits: &CartesianLimits,
    ) -> Result<Self, ReplayError> {
        const STEP_S: f64 = 0.01;
        let n = (seconds / STEP_S).ceil() as usize;
        let point = |k: usize| {
            let phase = std::f64::consts::TAU * k as f64 * STEP_S / period_s;
            nalgebra::Vector3::new(radius_m * (1.0 - phase.cos()), radius_m * phase.sin(), 0.0)
        };
        let steps: Vec<ReplayStep> = (0..n)
            .map(|k| {
                let d = point(k + 1) - point(k);
                ReplayStep {
                    dt_s: STEP_S,
                    delta: Isometry3::translation(d.x, d.y, d.z),
                    gripper_width_m: 0.08,
                }
            })
            .collect();
        Self::new(&steps, 0.08, limits)
    }

    /// Checks every waypoint, executed from `start`, lies in `workspace`.
    pub fn check_workspace(
        &self,
        start: &Isometry3<f64>,
        workspace: &WorkspaceBox,
    ) -> Result<(), ReplayError> {
        for (waypoint, d) in self.relative.iter().enumerate() {
            let p = (start * d).translation.vector;
            let position = [p.x, p.y, p.z];
            if !workspace.contains(&position) {
                return Err(ReplayError::LeavesWorkspace { waypoint, position });
            }
        }
        Ok(())
    }

    /// `T_0⁻¹·T_N`: the whole replay's motion relative to its start.
    pub fn relative_end(&self) -> Isometry3<f64> {
        self.relative[self.relative.len() - 1]
    }

    /// Duration after time scaling (s), gripper waits excluded.
    pub fn duration_s(&self) -> f64 {
        self.times[self.times.len() - 1]
    }

    /// Duration of the demonstration itself (s).
    pub fn demo_duration_s(&self) -> f64 {
        self.demo_duration_s
    }

    /// The gripper events, in waypoint order.
    pub fn gripper_events(&self) -> &[GripperEvent] {
        &self.events
    }

    /// Number of waypoints (steps + 1).
    pub fn len(&self) -> usize {
        self.relative.len()
    }

    /// Always false: a plan has at least two waypoints.
    pub fn is_empty(&self) -> bool {
        false
    }

    fn segment_at(&self, from: usize, t: f64) -> usize {
        let mut s = from;
        for _ in 0..MAX_SEGMENTS_PER_SAMPLE {
            if s + 1 < self.times.len() && t >= self.times[s + 1] {
                s += 1;
            } else {
                break;
            }
        }
        s.min(self.times.len() - 1)
    }

    fn relative_at(&self, segment: usize, t: f64) -> Isometry3<f64> {
        if segment + 1 >= self.times.len() {
            return self.relative_end();
        }
        let (t0, t1) = (self.times[segment], self.times[segment + 1]);
        let alpha = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
        let (a, b) = (&self.relative[segment], &self.relative[segment + 1]);
        let translation = a.translation.vector.lerp(&b.translation.vector, alpha);
        let rotation = a
            .rotation
            .try_slerp(&b.rotation, alpha, 1e-12)
            .unwrap_or(if alpha < 0.5 { a.rotation } else { b.rotation });
        Isometry3::from_parts(Translation3::from(translation), rotation)
    }
}

/// Stretches `durations` (segment j runs from waypoint j to j + 1 of `relative`) wherever the
/// reference's acceleration, measured over [`ACCELERATION_WINDOW_S`] on either side of a
/// waypoint, exceeds [`REPLAY_ACCELERATION_FRACTION`] of the limits: the window's segments on
/// each side whose slowing lessens the change ([`stretched_sides`]) are slowed by the square
/// root of the excess (an acceleration scales with the square of the time taken). Stretching
/// only ever slows the reference, so the velocity bound holds.
fn ease_accelerations(
    relative: &[Isometry3<f64>],
    durations: &mut [f64],
    limits: &CartesianLimits,
) {
    let a_max = limits.translation.acceleration * REPLAY_ACCELERATION_FRACTION;
    let alpha_max = limits.rotation.acceleration * REPLAY_ACCELERATION_FRACTION;
    let n = durations.len();
    let mut scale = vec![1.0f64; n];
    for _ in 0..ACCELERATION_PASSES {
        let mut times = Vec::with_capacity(n + 1);
        times.push(0.0);
        for dt in durations.iter() {
            times.push(times[times.len() - 1] + dt);
        }
        scale.fill(1.0);
        let mut stretched = false;
        // The waypoints a window's reach away on either side, moved along with `j`; the arm
        // is at rest before the first waypoint (the replay starts from a settled pose).
        let (mut lo, mut hi) = (0usize, 0usize);
        for j in 0..n {
            while times[j] - times[lo] > ACCELERATION_WINDOW_S && lo + 1 < j {
                lo += 1;
            }
            hi = hi.max(j + 1);
            while hi < n && times[hi] - times[j] < ACCELERATION_WINDOW_S {
                hi += 1;
            }
            let w = WindowVelocities::around(relative, &times, [lo, j, hi]);
            let translation_excess = (w.v_after - w.v_before).norm() / w.mean_h / a_max;
            let rotation_excess = (w.w_after - w.w_before).norm() / w.mean_h / alpha_max;
            let excess = translation_excess.max(rotation_excess);
            if excess > 1.0 + 1e-9 {
                stretched = true;
                let [by_before, by_after] = if translation_excess >= rotation_excess {
                    stretched_sides(&w.v_before, &w.v_after, excess.sqrt())
                } else {
                    stretched_sides(&w.w_before, &w.w_after, excess.sqrt())
                };
                for s in &mut scale[lo..j] {
                    *s = s.max(by_before);
                }
                for s in &mut scale[j..hi] {
                    *s = s.max(by_after);
                }
            }
        }
        if !stretched {
            break;
        }
        for (dt, s) in durations.iter_mut().zip(&scale) {
            *dt *= s;
        }
    }
}

/// The reference's mean velocities over the windows before and after a waypoint.
struct WindowVelocities {
    /// Linear velocity from the window's first waypoint to this one (m/s; zero at the start).
    v_before: Vector3<f64>,
    /// Linear velocity from this waypoint to the window's last (m/s).
    v_after: Vector3<f64>,
    /// Angular velocity before the waypoint (rad/s, in the moving frame; zero at the start).
    w_before: Vector3<f64>,
    /// Angular velocity after the waypoint (rad/s, in the moving frame).
    w_after: Vector3<f64>,
    /// Mean of the two windows' durations (s): the time over which the velocity changes.
    mean_h: f64,
}

impl WindowVelocities {
    /// The velocities around waypoint `j` of `relative` (reached at `times`), the windows
    /// reaching back to waypoint `lo` and on to `hi`; the arm is at rest before waypoint 0.
    fn around(relative: &[Isometry3<f64>], times: &[f64], [lo, j, hi]: [usize; 3]) -> Self {
        let (h_before, h_after) = (times[j] - times[lo], times[hi] - times[j]);
        let (a, b, c) = (&relative[lo], &relative[j], &relative[hi]);
        let (v_before, w_before) = if j > 0 {
            (
                (b.translation.vector - a.translation.vector) / h_before,
                (a.rotation.inverse() * b.rotation).scaled_axis() / h_before,
            )
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        Self {
            v_before,
            v_after: (c.translation.vector - b.translation.vector) / h_after,
            w_before,
            w_after: (b.rotation.inverse() * c.rotation).scaled_axis() / h_after,
            mean_h: (h_before + h_after) / 2.0,
        }
    }
}

/// How much to slow the window before and after a waypoint whose velocity changes from
/// `before` to `after` too fast (`by`: the square root of the excess), as `[before, after]`:
/// each side whose slowing lessens the change — a speed-up's side after the waypoint, a
/// slow-down's before it, both sides of a turn or a reversal —, a side slowed alone no further
/// than to the other side's speed. Slowing the slow side of a speed-up too left the reference
/// slower there than on either side: a lift that set off slowly and then sped up paused 2 cm
/// up.
fn stretched_sides(before: &Vector3<f64>, after: &Vector3<f64>, by: f64) -> [f64; 2] {
    let change = after - before;
    // change·after − change·before = |change|² > 0: at least one side lessens it.
    let (slow_before, slow_after) = (change.dot(before) < 0.0, change.dot(after) > 0.0);
    let to_speed_of = |side: &Vector3<f64>, other: &Vector3<f64>| {
        let other = other.norm();
        if other > 0.0 {
            by.min(side.norm() / other).max(1.0)
        } else {
            by
        }
    };
    match (slow_before, slow_after) {
        (false, true) => [1.0, to_speed_of(after, before)],
        (true, false) => [to_speed_of(before, after), 1.0],
        _ => [by, by],
    }
}

/// Splits the width signal into plateau-to-plateau changes.
fn gripper_events(widths: &[f64]) -> Vec<GripperEvent> {
    let mut events = Vec::new();
    let mut j = 0;
    while j + 1 < widths.len() {
        if (widths[j + 1] - widths[j]).abs() <= GRIPPER_MOTION_THRESHOLD_M {
            j += 1;
            continue;
        }
        let start = j;
        while j + 1 < widths.len() && (widths[j + 1] - widths[j]).abs() > GRIPPER_MOTION_THRESHOLD_M
        {
            j += 1;
        }
        events.push(GripperEvent {
            waypoint: start,
            target_width_m: widths[j],
            closing: widths[j] < widths[start],
        });
    }
    events
}

/// What the replay asks for at one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplaySample {
    /// Reference pose now.
    pub now: Isometry3<f64>,
    /// Reference pose one cycle ahead (gives the tracker the reference velocity).
    pub ahead: Isometry3<f64>,
    /// A gripper event reached this cycle.
    pub gripper: Option<GripperEvent>,
    /// True once the reference has reached the last waypoint.
    pub finished: bool,
}

/// Allocation-free playback state of a [`ReplayPlan`] executed from a start pose.
#[derive(Debug, Clone)]
pub struct ReplayCursor {
    start: Isometry3<f64>,
    time_s: f64,
    segment: usize,
    next_event: usize,
    paused: bool,
}

impl ReplayCursor {
    /// Playback from `start` (the arm's current commanded pose).
    pub fn new(start: Isometry3<f64>) -> Self {
        Self {
            start,
            time_s: 0.0,
            segment: 0,
            next_event: 0,
            paused: false,
        }
    }

    /// Freezes (or resumes) the replay clock, e.g. while the gripper moves.
    pub fn set_paused(&mut self, paused: bool) {
        self.paused = paused;
    }

    /// Whether the replay clock is frozen.
    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// Advances the replay clock by `dt` (unless paused) and samples the reference.
    pub fn advance(&mut self, plan: &ReplayPlan, dt: f64) -> ReplaySample {
        if !self.paused {
            self.time_s += dt;
        }
        self.segment = plan.segment_at(self.segment, self.time_s);
        let mut gripper = None;
        if let Some(event) = plan.events.get(self.next_event) {
            if event.waypoint <= self.segment {
                gripper = Some(*event);
                self.next_event += 1;
                // Hold the reference at the event's waypoint while the gripper moves.
                self.time_s = self.time_s.min(plan.times[event.waypoint]);
                self.segment = event.waypoint;
            }
        }
        let ahead_t = if self.paused || gripper.is_some() {
            self.time_s
        } else {
            self.time_s + dt
        };
        let ahead_segment = plan.segment_at(self.segment, ahead_t);
        ReplaySample {
            now: self.start * plan.relative_at(self.segment, self.time_s),
            ahead: self.start * plan.relative_at(ahead_segment, ahead_t),
            gripper,
            finished: self.time_s >= plan.duration_s() && self.next_event >= plan.events.len(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::test_limits;

    fn step(dx: f64, dt: f64, width: f64) -> ReplayStep {
        ReplayStep {
            dt_s: dt,
            delta: Isometry3::translation(dx, 0.0, 0.0),
            gripper_width_m: width,
        }
    }

    /// Each segment's speed in the plan (m/s).
    fn speeds(plan: &ReplayPlan) -> Vec<f64> {
        (0..plan.len() - 1)
            .map(|j| {
                let d = plan.relative[j].inverse() * plan.relative[j + 1];
                d.translation.vector.norm() / (plan.times[j + 1] - plan.times[j])
            })
            .collect()
    }

    #[test]
    fn fast_segments_are_stretched_to_what_the_generator_follows_along_any_axis() {
        // 1 cm in 10 ms is 1 m/s; the generator follows 0.25/√3 m/s along one axis.
        let steps = [step(0.01, 0.01, 0.08), step(0.001, 0.1, 0.08)];
        let plan = ReplayPlan::new(&steps, 0.08, &test_limits()).unwrap();
        let bound = test_limits().translation.velocity / 3f64.sqrt() * REPLAY_SPEED_FRACTION;
        for (j, v) in speeds(&plan).into_iter().enumerate() {
            assert!(v <= bound + 1e-12, "segment {j} at {v:.4} m/s");
        }
        assert!((plan.demo_duration_s() - 0.11).abs() < 1e-12);
        assert!((plan.relative_end().translation.x - 0.011).abs() < 1e-15);
    }

    #[test]
    fn a_demo_within_every_bound_keeps_its_own_timing() {
        // 1 mm per 100 ms from rest: 1 cm/s, reached at 0.2 m/s².
        let steps = vec![step(0.001, 0.1, 0.08); 10];
        let plan = ReplayPlan::new(&steps, 0.08, &test_limits()).unwrap();
        assert!(
            (plan.duration_s() - 1.0).abs() < 1e-12,
            "{}",
            plan.duration_s()
        );
    }

    #[test]
    fn a_slow_start_then_a_fast_lift_ramps_up_without_a_pause() {
        // 1 mm per frame at 30 Hz, then 3.3 mm per frame: the jump is 2.1 m/s², beyond the
        // 0.58 m/s² the reference may use. Slowing the jump's neighbourhood alike left the
        // reference slower there than on either side: the arm paused 2 cm into a lift.
        let frame = 1.0 / 30.0;
        let mut steps = vec![step(0.001, frame, 0.08); 6];
        steps.extend(vec![step(0.0033, frame, 0.08); 20]);
        let limits = test_limits();
        let plan = ReplayPlan::new(&steps, 0.08, &limits).unwrap();
        let v = speeds(&plan);
        for j in 1..v.len() - 1 {
            let before = v[..j].iter().cloned().fold(0.0, f64::max);
            let after = v[j + 1..].iter().cloned().fold(0.0, f64::max);
            assert!(
                v[j] >= before.min(after) - 1e-9,
                "segment {j} at {:.4} m/s, between {before:.4} and {after:.4} m/s: {v:.4?}",
                v[j]
            );
        }
        assert!(
            plan.duration_s() < 2.0 * plan.demo_duration_s(),
            "{:.2} s for a {:.2} s demo",
            plan.duration_s(),
            plan.demo_duration_s()
        );
    }

    #[test]
    fn width_plateaus_become_grasp_and_release_events() {
        let widths = [0.08, 0.08, 0.06, 0.04, 0.03, 0.03, 0.03, 0.05, 0.08, 0.08];
        let steps: Vec<_> = widths[1..].iter().map(|&w| step(0.0, 0.033, w)).collect();
        let plan = ReplayPlan::new(&steps, widths[0], &test_limits()).unwrap();
        let e = plan.gripper_events();
        assert_eq!(e.len(), 2);
        assert_eq!((e[0].waypoint, e[0].closing), (1, true));
        assert!((e[0].target_width_m - 0.03).abs() < 1e-12);
        assert_eq!((e[1].waypoint, e[1].closing), (6, false));
    }

    #[test]
    fn cursor_plays_from_the_start_pose_and_finishes_at_the_relative_end() {
        let start = Isometry3::new(Vector3::new(0.3, 0.1, 0.4), Vector3::new(3.0, 0.0, 0.0));
        let steps = [ReplayStep {
            dt_s: 0.5,
            delta: Isometry3::new(Vector3::new(0.02, 0.0, 0.01), Vector3::z() * 0.2),
            gripper_width_m: 0.08,
        }];
        let plan = ReplayPlan::new(&steps, 0.08, &test_limits()).unwrap();
        let mut cursor = ReplayCursor::new(start);
        let mut last = cursor.advance(&plan, 0.0);
        for _ in 0..5_000 {
            last = cursor.advance(&plan, 0.001);
        }
        assert!(
            last.finished,
            "not done in 5 s: {} s planned",
            plan.duration_s()
        );
        let expected = start * plan.relative_end();
        assert!((last.now.translation.vector - expected.translation.vector).norm() < 1e-12);
    }

    #[test]
    fn replay_leaving_the_workspace_is_refused() {
        let plan = ReplayPlan::new(&[step(0.5, 1.0, 0.08)], 0.08, &test_limits()).unwrap();
        let ws = WorkspaceBox {
            min: [0.0; 3],
            max: [0.6; 3],
        };
        let err = plan
            .check_workspace(&Isometry3::translation(0.3, 0.3, 0.3), &ws)
            .unwrap_err();
        assert!(matches!(
            err,
            ReplayError::LeavesWorkspace { waypoint: 1, .. }
        ));
    }
}
