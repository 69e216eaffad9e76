//! The simulated Panda at Cartesian level, behind both the `mock` backend and the fake Franka:
//! the measured pose follows the commanded one with a first-order lag, the hand moves at a
//! bounded speed, and every command is checked like the real robot checks it.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::Isometry3;
use osil_shared::config::{FaultConfig, SimArmConfig};
use osil_shared::limits::PANDA_LIMITS;
use osil_shared::se3::isometry_from_rows;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

use osil_shared::limits::CYCLE_S;
use osil_shared::reflex::Reflex;

use crate::hand::SimGripper;
use crate::limit_check::FiniteDifferenceMonitor;

/// Lost commands in a row after which the Franka stops (communication_constraints_violation).
pub const MAX_LOST_IN_A_ROW: u32 = 20;
/// Relative slack of the simulated robot's limit checks (floating-point noise only).
const CHECK_TOLERANCE: f64 = 1e-6;

/// Seeded, reproducible fault injection.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    config: FaultConfig,
    rng: SmallRng,
    reflex_fired: bool,
}

impl FaultInjector {
    /// An injector following `config` (seeded from `config.seed`).
    pub fn new(config: &FaultConfig) -> Self {
        Self {
            config: config.clone(),
            rng: SmallRng::seed_from_u64(config.seed),
            reflex_fired: false,
        }
    }

    /// Whether this cycle's command (mock) or state packet (fake Franka) is lost.
    pub fn lose_cycle(&mut self) -> bool {
        self.config.lost_cycle_probability > 0.0
            && self.rng.random_bool(self.config.lost_cycle_probability)
    }

    /// How late this cycle starts, if it is one of the injected late cycles.
    pub fn late_cycle(&mut self) -> Option<Duration> {
        (self.config.late_cycle_probability > 0.0
            && self.rng.random_bool(self.config.late_cycle_probability))
        .then(|| Duration::from_micros(self.config.late_cycle_us))
    }

    /// Whether the injected reflex is due at `motion_time_s` (fires once).
    pub fn reflex_due(&mut self, motion_time_s: f64) -> bool {
        match self.config.reflex_at_s {
            Some(t) if !self.reflex_fired && motion_time_s >= t => {
                self.reflex_fired = true;
                true
            }
            _ => false,
        }
    }
}

/// The simulated arm.
#[derive(Debug)]
pub struct SimPanda {
    commanded: Isometry3<f64>,
    measured: Isometry3<f64>,
    lag_s: f64,
    monitor: FiniteDifferenceMonitor,
    time_s: f64,
    motion_time_s: f64,
    in_motion: bool,
    ticks: u64,
    last_stamp: Option<u64>,
    lost_in_a_row: u32,
    reflex: Option<Reflex>,
    gripper: Arc<SimGripper>,
    faults: FaultInjector,
}

impl SimPanda {
    /// A simulated arm at rest at the configured initial pose.
    pub fn new(config: &SimArmConfig) -> Self {
        let start =
            isometry_from_rows(&config.initial_pose).expect("validated by the config loader");
        Self {
            commanded: start,
            measured: start,
            lag_s: config.measured_lag_s,
            monitor: FiniteDifferenceMonitor::new(&start, PANDA_LIMITS, CHECK_TOLERANCE),
            time_s: 0.0,
            motion_time_s: 0.0,
            in_motion: false,
            ticks: 0,
            last_stamp: None,
            lost_in_a_row: 0,
            reflex: None,
            gripper: SimGripper::new(
                config.gripper_width_m,
                config.gripper_max_width_m,
                config.gripper_max_speed_m_s,
            ),
            faults: FaultInjector::new(&config.faults),
        }
    }

    /// The measured pose `O_T_EE`.
    pub fn measured(&self) -> Isometry3<f64> {
        self.measured
    }

    /// The last accepted command `O_T_EE_c`.
    pub fn commanded(&self) -> Isometry3<f64> {
        self.commanded
    }

    /// The commanded twist and its rate of change (`O_dP_EE_c`, `O_ddP_EE_c`), from the
    /// commands accepted in this motion; zero when no motion runs.
    pub fn commanded_twist(&self) -> ([f64; 6], [f64; 6]) {
        if self.in_motion {
            self.monitor.twist()
        } else {
            ([0.0; 6], [0.0; 6])
        }
    }

    /// Simulated time since the arm started (s).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The simulated hand, shared (for a gripper thread).
    pub fn gripper(&self) -> Arc<SimGripper> {
        self.gripper.clone()
    }

    /// The simulated hand.
    pub fn hand(&self) -> &SimGripper {
        &self.gripper
    }

    /// The fault injector (the loops driving the arm draw lost and late cycles from it).
    pub fn faults(&mut self) -> &mut FaultInjector {
        &mut self.faults
    }

    /// Starts a motion; refused while a reflex is active.
    pub fn begin_motion(&mut self) -> Result<(), Reflex> {
        if let Some(r) = self.reflex {
            return Err(r);
        }
        self.monitor.reset(&self.commanded);
        self.in_motion = true;
        self.motion_time_s = 0.0;
        self.last_stamp = None;
        self.lost_in_a_row = 0;
        Ok(())
    }

    /// Ends the motion normally.
    pub fn end_motion(&mut self) {
        self.in_motion = false;
    }

    /// Whether a motion is running.
    pub fn in_motion(&self) -> bool {
        self.in_motion
    }

    /// The active reflex, if any.
    pub fn reflex(&self) -> Option<Reflex> {
        self.reflex
    }

    /// Automatic error recovery: clears the reflex.
    pub fn recover(&mut self) {
        self.reflex = None;
        self.in_motion = false;
    }

    /// One millisecond of simulated time with this cycle's command (`None`: it was lost).
    pub fn tick(&mut self, command: Option<&Isometry3<f64>>) -> Result<(), Reflex> {
        let stamp = self.ticks + 1;
        self.tick_stamped(command.map(|pose| (pose, stamp)))
    }

    /// One millisecond of simulated time with the newest command received, stamped with the
    /// control cycle it was computed for (the fake Franka's message id). Velocities are taken
    /// over the stamps' spacing, so a command that arrives a cycle late is judged by the time
    /// it was meant for; a command not newer than the last one is ignored.
    pub fn tick_stamped(&mut self, command: Option<(&Isometry3<f64>, u64)>) -> Result<(), Reflex> {
        self.ticks += 1;
        self.time_s += CYCLE_S;
        self.gripper.step(CYCLE_S);
        let alpha = if self.lag_s > 0.0 {
            CYCLE_S / (self.lag_s + CYCLE_S)
        } else {
            1.0
        };
        if self.in_motion {
            self.motion_time_s += CYCLE_S;
            let fresh =
                command.filter(|(_, stamp)| self.last_stamp.is_none_or(|last| *stamp > last));
            let result = self.accept(fresh);
            if let Err(r) = result {
                self.reflex = Some(r);
                self.in_motion = false;
            }
            self.follow(alpha);
            return result;
        }
        self.follow(alpha);
        Ok(())
    }

    fn accept(&mut self, command: Option<(&Isometry3<f64>, u64)>) -> Result<(), Reflex> {
        if self.faults.reflex_due(self.motion_time_s) {
            return Err(Reflex::CartesianReflex);
        }
        let Some((pose, stamp)) = command else {
            self.lost_in_a_row += 1;
            if self.lost_in_a_row >= MAX_LOST_IN_A_ROW {
                return Err(Reflex::CommunicationConstraintsViolation);
            }
            return Ok(());
        };
        let finite = pose
            .translation
            .vector
            .iter()
            .chain(pose.rotation.coords.iter())
            .all(|x| x.is_finite());
        if !finite {
            return Err(Reflex::CartesianPositionMotionGeneratorInvalidFrame);
        }
        let cycles = self.last_stamp.map_or(1, |last| stamp - last);
        self.monitor
            .observe(pose, cycles as f64 * CYCLE_S)
            .map_err(|v| v.reflex())?;
        self.commanded = *pose;
        self.last_stamp = Some(stamp);
        self.lost_in_a_row = 0;
        Ok(())
    }

    fn follow(&mut self, alpha: f64) {
        let translation = self
            .measured
            .translation
            .vector
            .lerp(&self.commanded.translation.vector, alpha);
        let rotation = self
            .measured
            .rotation
            .try_slerp(&self.commanded.rotation, alpha, 1e-12)
            .unwrap_or(self.commanded.rotation);
        self.measured = Isometry3::from_parts(translation.into(), rotation);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measured_pose_lags_then_converges() {
        let mut sim = SimPanda::new(&SimArmConfig::default());
        let start = sim.commanded();
        sim.begin_motion().unwrap();
        // Creep 1 µm per cycle along x (within every Panda limit).
        let mut target = start;
        for _ in 0..50 {
            target.translation.x += 1e-6;
            sim.tick(Some(&target)).unwrap();
        }
        let lag = target.translation.x - sim.measured().translation.x;
        assert!(lag > 1e-6, "the measured pose trails the command ({lag})");
        for _ in 0..200 {
            sim.tick(Some(&target)).unwrap();
        }
        assert!((sim.measured().translation.x - target.translation.x).abs() < 1e-9);
    }

    #[test]
    fn the_commanded_twist_is_reported_as_the_robot_reports_it_and_zero_after_the_motion() {
        let mut sim = SimPanda::new(&SimArmConfig::default());
        let start = sim.commanded();
        sim.begin_motion().unwrap();
        assert_eq!(sim.commanded_twist(), ([0.0; 6], [0.0; 6]));
        // Accelerating at 2 m/s² along x and 1 rad/s² about z (every Panda limit kept).
        let (a, alpha) = (2.0, 1.0);
        for k in 1..=20 {
            let t = k as f64 * CYCLE_S;
            let turn = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(
                0.0,
                0.0,
                0.5 * alpha * t * t,
            ));
            let pose = Isometry3::from_parts(
                (start.translation.vector + nalgebra::Vector3::x() * 0.5 * a * t * t).into(),
                turn * start.rotation,
            );
            sim.tick(Some(&pose)).unwrap();
        }
        let (twist, rate) = sim.commanded_twist();
        // The last step's mean velocity (the middle of the last cycle) and the acceleration.
        let mid = 19.5 * CYCLE_S;
        assert!((twist[0] - a * mid).abs() < 1e-9, "{twist:?}");
        assert!((twist[5] - alpha * mid).abs() < 1e-9, "{twist:?}");
        assert!(twist[1].abs() < 1e-9 && twist[3].abs() < 1e-9);
        assert!(
            (rate[0] - a).abs() < 1e-6 && (rate[5] - alpha).abs() < 1e-6,
            "{rate:?}"
        );
        sim.end_motion();
        assert_eq!(sim.commanded_twist(), ([0.0; 6], [0.0; 6]));
    }

    #[test]
    fn a_pose_step_raises_the_velocity_reflex_and_blocks_motion_until_recovery() {
        let mut sim = SimPanda::new(&SimArmConfig::default());
        sim.begin_motion().unwrap();
        let jump = Isometry3::translation(0.01, 0.0, 0.0) * sim.commanded();
        assert_eq!(
            sim.tick(Some(&jump)),
            Err(Reflex::CartesianMotionGeneratorVelocityLimitsViolation)
        );
        assert!(sim.begin_motion().is_err());
        sim.recover();
        assert!(sim.begin_motion().is_ok());
    }

    #[test]
    fn twenty_lost_commands_stop_the_arm() {
        let mut sim = SimPanda::new(&SimArmConfig::default());
        sim.begin_motion().unwrap();
        for _ in 0..MAX_LOST_IN_A_ROW - 1 {
            sim.tick(None).unwrap();
        }
        assert_eq!(
            sim.tick(None),
            Err(Reflex::CommunicationConstraintsViolation)
        );
    }

    #[test]
    fn late_commands_are_judged_by_their_stamps_not_their_arrival() {
        let mut sim = SimPanda::new(&SimArmConfig::default());
        let start = sim.commanded();
        sim.begin_motion().unwrap();
        // A smooth ramp to 0.1 m/s (acceleration 1 m/s²), one command per stamp.
        let at = |k: u64| {
            let t = k as f64 * CYCLE_S;
            let x = if t < 0.1 {
                0.5 * t * t
            } else {
                0.005 + 0.1 * (t - 0.1)
            };
            Isometry3::translation(x, 0.0, 0.0) * start
        };
        let mut stamp = 0;
        for tick in 0..400u64 {
            // For three ticks in every seven the commands arrive one cycle late: the first
            // late tick brings nothing new, the next ones bring commands meant for a cycle
            // earlier than their arrival.
            let delay = u64::from((3..6).contains(&(tick % 7)));
            stamp = tick + 1 - delay;
            sim.tick_stamped(Some((&at(stamp), stamp))).unwrap();
        }
        assert!(stamp > 390);
        // Judged by arrival instead, the late commands would look like velocity jumps.
        assert!(sim.reflex().is_none());
    }
}
