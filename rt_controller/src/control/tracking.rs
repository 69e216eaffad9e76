//! Incremental ΔT tracking: turns a sidecar correction into a new tracking target, or a
//! reason to refuse it.
//!
//! The target is `T_O_ee(capture) · ΔT_ee^gain`: the arm pose when the image was taken (from
//! a history of measured poses, so the motion made while the sidecar computed does not bias
//! the step), moved by the gained correction (translation scaled, rotation slerped). With
//! `gain = 1` this is the paper's full step. Everything here is allocation-free.

use heapless::HistoryBuf;
use nalgebra::{Isometry3, Matrix4};
use osil_shared::config::{TrackingConfig, WorkspaceBox, POSE_HISTORY_MS};
use osil_shared::ipc::{Correction, Reason};
use osil_shared::se3::{check_rigid, isometry_from_matrix, RigidityError};

/// Cycles of pose history kept (≥ [`POSE_HISTORY_MS`] at 1 kHz).
pub const HISTORY_LEN: usize = 2048;
const _: () = assert!(HISTORY_LEN as f64 >= POSE_HISTORY_MS);

/// A capture time this far ahead of the controller's clock is still accepted (clock reads
/// in two processes are not simultaneous).
const FUTURE_TOLERANCE_NS: u64 = 2_000_000;

#[derive(Debug, Clone, Copy)]
struct Stamped {
    time_ns: u64,
    pose: Isometry3<f64>,
}

/// The measured poses of the last [`HISTORY_LEN`] cycles, by `CLOCK_MONOTONIC` time.
pub struct PoseHistory {
    ring: HistoryBuf<Stamped, HISTORY_LEN>,
}

impl Default for PoseHistory {
    fn default() -> Self {
        Self {
            ring: HistoryBuf::new(),
        }
    }
}

impl PoseHistory {
    /// Records the pose measured at `time_ns` (times must not decrease).
    pub fn push(&mut self, time_ns: u64, pose: Isometry3<f64>) {
        self.ring.write(Stamped { time_ns, pose });
    }

    /// The pose at `time_ns`, interpolated between the two cycles around it; the newest pose
    /// for times after it; `None` for times before the oldest.
    pub fn at(&self, time_ns: u64) -> Option<Isometry3<f64>> {
        let (older, newer) = self.ring.as_slices();
        let newest = self.ring.recent()?;
        if time_ns >= newest.time_ns {
            return Some(newest.pose);
        }
        // The two slices are each sorted and `older` precedes `newer`: search the right one.
        let slice = match newer.first() {
            Some(first) if time_ns >= first.time_ns => newer,
            _ => older,
        };
        let i = slice.partition_point(|s| s.time_ns <= time_ns);
        if i == 0 {
            // Before this slice's first sample: only fine if that is the join between slices.
            let before = older.last().filter(|_| std::ptr::eq(slice, newer))?;
            return Some(interpolate(before, &slice[0], time_ns));
        }
        let a = &slice[i - 1];
        let b = match slice.get(i) {
            Some(b) => b,
            None => newer.first()?,
        };
        Some(interpolate(a, b, time_ns))
    }
}

fn interpolate(a: &Stamped, b: &Stamped, time_ns: u64) -> Isometry3<f64> {
    let span = b.time_ns.saturating_sub(a.time_ns);
    if span == 0 {
        return a.pose;
    }
    let s = (time_ns.saturating_sub(a.time_ns)) as f64 / span as f64;
    a.pose.lerp_slerp(&b.pose, s.clamp(0.0, 1.0))
}

/// Checks corrections and computes their targets.
pub struct CorrectionTracker {
    gain: f64,
    max_step_m: f64,
    max_step_rad: f64,
    max_age_ns: u64,
    workspace: WorkspaceBox,
    history: Box<PoseHistory>,
}

impl CorrectionTracker {
    /// A tracker with the configured gain, step limits and age, inside `workspace`.
    pub fn new(config: &TrackingConfig, workspace: &WorkspaceBox) -> Self {
        Self {
            gain: config.gain,
            max_step_m: config.max_step_m,
            max_step_rad: config.max_step_deg.to_radians(),
            max_age_ns: (config.max_age_ms * 1e6) as u64,
            workspace: *workspace,
            history: Box::default(),
        }
    }

    /// Records this cycle's measured pose.
    pub fn record(&mut self, time_ns: u64, measured: &Isometry3<f64>) {
        self.history.push(time_ns, *measured);
    }

    /// The target `correction` asks for at controller time `now_ns`, or why it is refused.
    pub fn target(&self, correction: &Correction, now_ns: u64) -> Result<Isometry3<f64>, Reason> {
        if correction.delta_ee.iter().any(|x| !x.is_finite()) {
            return Err(Reason::NonFinite);
        }
        let matrix = Matrix4::from_column_slice(&correction.delta_ee);
        match check_rigid(&matrix) {
            Ok(()) => {}
            Err(RigidityError::NonFinite) => return Err(Reason::NonFinite),
            Err(_) => return Err(Reason::NotRigid),
        }
        let delta = isometry_from_matrix(&matrix).map_err(|_| Reason::NotRigid)?;
        if delta.translation.vector.norm() > self.max_step_m
            || delta.rotation.angle() > self.max_step_rad
        {
            return Err(Reason::StepTooLarge);
        }
        let capture = correction.capture_time_ns;
        if capture > now_ns + FUTURE_TOLERANCE_NS
            || now_ns.saturating_sub(capture) > self.max_age_ns
        {
            return Err(Reason::Stale);
        }
        let at_capture = self.history.at(capture).ok_or(Reason::Stale)?;
        // A converged correction is the last, small residual: it is applied in full.
        let gain = if correction.converged != 0 {
            1.0
        } else {
            self.gain
        };
        let step = Isometry3::identity().lerp_slerp(&delta, gain);
        let target = at_capture * step;
        let p = target.translation.vector;
        if !self.workspace.contains(&[p.x, p.y, p.z]) {
            return Err(Reason::OutsideWorkspace);
        }
        Ok(target)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use osil_shared::se3::isometry_to_franka;

    const WORKSPACE: WorkspaceBox = WorkspaceBox {
        min: [0.0, -1.0, 0.0],
        max: [1.0, 1.0, 1.0],
    };

    fn pose_at_ms(ms: u64) -> Isometry3<f64> {
        // Moves 0.1 mm along x per millisecond, from x = 0.3.
        Isometry3::translation(0.3 + ms as f64 * 1e-4, 0.0, 0.5)
    }

    fn tracker(gain: f64) -> CorrectionTracker {
        let config = TrackingConfig {
            gain,
            ..TrackingConfig::default()
        };
        let mut t = CorrectionTracker::new(&config, &WORKSPACE);
        for ms in 0..3000 {
            t.record(ms * 1_000_000, &pose_at_ms(ms));
        }
        t
    }

    fn correction(delta: &Isometry3<f64>, capture_ms: u64) -> Correction {
        Correction {
            seq: 1,
            capture_time_ns: capture_ms * 1_000_000,
            sent_ns: 0,
            subtask: 0,
            converged: 0,
            delta_ee: isometry_to_franka(delta),
        }
    }

    #[test]
    fn the_gain_damps_corrections_but_a_converged_one_is_applied_in_full() {
        let t = tracker(0.5);
        let delta = Isometry3::translation(0.002, 0.0, 0.0);
        let mut c = correction(&delta, 1000);
        let damped = t.target(&c, 1_050_000_000).unwrap();
        assert!((damped.translation.x - (pose_at_ms(1000).translation.x + 0.001)).abs() < 1e-9);
        c.converged = 1;
        let full = t.target(&c, 1_050_000_000).unwrap();
        assert!((full.translation.x - (pose_at_ms(1000).translation.x + 0.002)).abs() < 1e-9);
    }

    #[test]
    fn history_interpolates_and_forgets() {
        let t = tracker(1.0);
        // 3000 cycles written into 2048 slots: the oldest kept is 952 ms.
        let at = t.history.at(2_500_500_000).unwrap();
        assert!((at.translation.x - (0.3 + 0.25005)).abs() < 1e-9);
        // Across the ring's wrap point and at both ends.
        for ms in [952, 953, 1999, 2047, 2048, 2999] {
            let p = t.history.at(ms * 1_000_000 + 250_000).unwrap();
            let want = 0.3 + (ms.min(2999) as f64 + if ms < 2999 { 0.25 } else { 0.0 }) * 1e-4;
            assert!(
                (p.translation.x - want).abs() < 1e-9,
                "{ms}: {}",
                p.translation.x
            );
        }
        assert!(t.history.at(951_000_000).is_none());
        assert!(PoseHistory::default().at(0).is_none());
    }

    #[test]
    fn target_uses_the_pose_at_capture_time_and_the_gain() {
        let delta = Isometry3::from_parts(
            Translation3::new(0.0, 0.02, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2),
        );
        let now = 2_900_000_000;
        let full = tracker(1.0)
            .target(&correction(&delta, 2_800), now)
            .unwrap();
        let expected = pose_at_ms(2_800) * delta;
        assert!((full.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!(full.rotation.angle_to(&expected.rotation) < 1e-12);
        let half = tracker(0.5)
            .target(&correction(&delta, 2_800), now)
            .unwrap();
        assert!((half.translation.y - 0.01).abs() < 1e-12);
        assert!((half.rotation.angle() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn bad_corrections_are_refused_with_their_reason() {
        let t = tracker(1.0);
        let now = 2_900_000_000;
        let small = Isometry3::translation(0.0, 0.0, 0.01);
        let mut nan = correction(&small, 2_890);
        nan.delta_ee[12] = f64::NAN;
        assert_eq!(t.target(&nan, now), Err(Reason::NonFinite));
        let mut scaled = correction(&small, 2_890);
        for i in [0, 5, 10] {
            scaled.delta_ee[i] = 1.1;
        }
        assert_eq!(t.target(&scaled, now), Err(Reason::NotRigid));
        let jump = correction(&Isometry3::translation(1.0, 0.0, 0.0), 2_890);
        assert_eq!(t.target(&jump, now), Err(Reason::StepTooLarge));
        let turn = Isometry3::rotation(Vector3::new(0.0, 0.0, 60f64.to_radians()));
        assert_eq!(
            t.target(&correction(&turn, 2_890), now),
            Err(Reason::StepTooLarge)
        );
        assert_eq!(
            t.target(&correction(&small, 2_300), now),
            Err(Reason::Stale)
        );
        assert_eq!(
            t.target(&correction(&small, 2_910), now),
            Err(Reason::Stale)
        );
        let out = correction(&Isometry3::translation(0.0, 0.0, 0.14), 3_000);
        let mut high = tracker(1.0);
        high.record(3_000_000_000, &Isometry3::translation(0.5, 0.0, 0.9));
        assert_eq!(
            high.target(&out, 3_000_000_000),
            Err(Reason::OutsideWorkspace)
        );
        assert!(t.target(&correction(&small, 2_890), now).is_ok());
    }
}
