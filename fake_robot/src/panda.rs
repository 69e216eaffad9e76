//! The simulated Panda, behind both the `mock` backend and the fake Franka, in one of two
//! [`Model`]s. With its joints (the fake Franka, the robot as it is): the seven joints follow
//! the commanded ones with a first-order lag and the measured pose is their forward
//! kinematics; a Cartesian command becomes joints by inverse kinematics with the elbow held,
//! as the robot's Cartesian motion generator does it, and is checked per joint too. At
//! Cartesian level (the mock arm): the measured pose follows the commanded one with the same
//! lag, and only the Cartesian limits hold. The hand moves at a bounded speed, and every
//! command is checked like the real robot checks it.

use std::sync::Arc;
use std::time::Duration;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_shared::config::{FaultConfig, SimArmConfig};
use osil_shared::kinematics::{self, Joints};
use osil_shared::limits::PANDA_LIMITS;
use osil_shared::se3::isometry_from_rows;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

use osil_shared::limits::CYCLE_S;
use osil_shared::reflex::Reflex;

use crate::hand::SimGripper;
use crate::limit_check::{Derivative, FiniteDifferenceMonitor, JointMonitor, JointSource};
use crate::plant::{JointTarget, Plant, PlantReading};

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

/// How much of the Panda is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    /// The TCP only: the Cartesian limits, no joints (the mock arm; its poses need not be
    /// reachable with a held elbow).
    Cartesian,
    /// The seven joints under the TCP: inverse kinematics, joint limits and their reflexes,
    /// joint motions (the fake Franka).
    Joints,
}

/// One cycle's command, of the kind its motion's generator takes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionCommand {
    /// Joint positions (rad).
    JointPosition(Joints),
    /// Joint velocities (rad/s).
    JointVelocity(Joints),
    /// An end-effector pose, and the elbow (joint 3's angle) if the client commands it.
    CartesianPose(Isometry3<f64>, Option<f64>),
    /// An end-effector twist `[v; ω]` (base frame), and the elbow if commanded.
    CartesianVelocity([f64; 6], Option<f64>),
}

/// The joints as the robot reports them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    /// Measured positions `q`.
    pub q: Joints,
    /// Desired (commanded) positions `q_d`.
    pub q_d: Joints,
    /// Measured velocities `dq`.
    pub dq: Joints,
    /// Desired velocities `dq_d`.
    pub dq_d: Joints,
    /// Desired accelerations `ddq_d`.
    pub ddq_d: Joints,
}

/// The simulated arm.
#[derive(Debug)]
pub struct SimPanda {
    model: Model,
    commanded: Isometry3<f64>,
    measured: Isometry3<f64>,
    /// Measured and commanded joints, and the measured joint velocities.
    q: Joints,
    q_c: Joints,
    dq: Joints,
    /// `F_T_EE`: the Franka Hand's TCP.
    flange_to_tcp: Isometry3<f64>,
    /// Joint 3's angle, held by the Cartesian motion generator's inverse kinematics.
    elbow: f64,
    lag_s: f64,
    monitor: FiniteDifferenceMonitor,
    joint_monitor: JointMonitor,
    time_s: f64,
    motion_time_s: f64,
    in_motion: bool,
    ticks: u64,
    last_stamp: Option<u64>,
    lost_in_a_row: u32,
    reflex: Option<Reflex>,
    gripper: Arc<SimGripper>,
    faults: FaultInjector,
    /// The physics under the joints (None: they follow their command with the lag).
    plant: Option<Box<dyn Plant>>,
    /// The plant's last reading (torques, contact wrench).
    reading: Option<PlantReading>,
    /// Whether the running motion's commands are joint commands.
    joint_motion: bool,
}

impl SimPanda {
    /// A simulated arm at Cartesian level at rest at the configured initial pose.
    pub fn new(config: &SimArmConfig) -> Self {
        Self::of(Model::Cartesian, config)
    }

    /// A simulated arm with its joints at rest at the configured initial pose (the joints
    /// solved from the ready pose; the config loader checked that the Panda reaches it).
    pub fn with_joints(config: &SimArmConfig) -> Self {
        Self::of(Model::Joints, config)
    }

    /// A simulated arm whose joints and fingers are `plant`'s (a physics engine), placed at
    /// rest at the configured initial pose; the joint controller tracks the commanded joints
    /// and what the plant's joints measure is the arm's state.
    pub fn with_plant(config: &SimArmConfig, mut plant: Box<dyn Plant>) -> Self {
        let mut sim = Self::of(Model::Joints, config);
        plant.place(&sim.q, sim.gripper.width_m());
        sim.plant = Some(plant);
        sim
    }

    fn of(model: Model, config: &SimArmConfig) -> Self {
        let start =
            isometry_from_rows(&config.initial_pose).expect("validated by the config loader");
        let q = kinematics::start_joints(&start).expect("validated by the config loader");
        let flange_to_tcp = kinematics::flange_to_hand_tcp();
        // The pose the joints put the TCP at (equal to `start` within the solver's 1e-11).
        let start = kinematics::forward(&q, &flange_to_tcp);
        Self {
            model,
            commanded: start,
            measured: start,
            q,
            q_c: q,
            dq: [0.0; 7],
            flange_to_tcp,
            elbow: q[2],
            lag_s: config.measured_lag_s,
            monitor: FiniteDifferenceMonitor::new(&start, PANDA_LIMITS, CHECK_TOLERANCE),
            joint_monitor: JointMonitor::new(&q, CHECK_TOLERANCE),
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
            plant: None,
            reading: None,
            joint_motion: false,
        }
    }

    /// What the plant measured in the last cycle (None without a plant): joint torques,
    /// external torques and the contact wrench on the end effector.
    pub fn plant_reading(&self) -> Option<&PlantReading> {
        self.reading.as_ref()
    }

    /// The joints: measured and desired positions, velocities, desired accelerations (at
    /// Cartesian level, the start's joints at rest).
    pub fn joints(&self) -> JointState {
        let (dq_d, ddq_d) = if self.in_motion {
            self.joint_monitor.rates()
        } else {
            ([0.0; 7], [0.0; 7])
        };
        JointState {
            q: self.q,
            q_d: self.q_c,
            dq: self.dq,
            dq_d,
            ddq_d,
        }
    }

    /// Whether the arm has joints to report (the [`Model::Joints`] arm; at Cartesian level
    /// its joints stay the start's).
    pub fn reports_joints(&self) -> bool {
        self.model == Model::Joints
    }

    /// The TCP's transform from the flange, `F_T_EE` (the Franka Hand's).
    pub fn flange_to_tcp(&self) -> Isometry3<f64> {
        self.flange_to_tcp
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

    /// Starts a motion, at rest where the arm is commanded (each cycle's [`MotionCommand`]
    /// says which generator it runs); refused while a reflex is active.
    pub fn begin_motion(&mut self) -> Result<(), Reflex> {
        if let Some(r) = self.reflex {
            return Err(r);
        }
        self.monitor.reset(&self.commanded);
        self.joint_monitor = JointMonitor::new(&self.q_c, CHECK_TOLERANCE);
        self.elbow = self.q_c[2];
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

    /// One millisecond of simulated time with this cycle's pose command (`None`: it was lost).
    pub fn tick(&mut self, command: Option<&Isometry3<f64>>) -> Result<(), Reflex> {
        let stamp = self.ticks + 1;
        self.tick_stamped(command.map(|pose| (MotionCommand::CartesianPose(*pose, None), stamp)))
    }

    /// One millisecond of simulated time with the newest command received, stamped with the
    /// control cycle it was computed for (the fake Franka's message id). Velocities are taken
    /// over the stamps' spacing, so a command that arrives a cycle late is judged by the time
    /// it was meant for; a command not newer than the last one is ignored.
    pub fn tick_stamped(&mut self, command: Option<(MotionCommand, u64)>) -> Result<(), Reflex> {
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
            let mut result = self.accept(fresh);
            if let Err(r) = result {
                self.stop_with(r);
            }
            let contact = self.follow(alpha);
            if let (Ok(()), Some(r)) = (result, contact) {
                // A contact beyond the collision thresholds: the robot stops where it is.
                self.stop_with(r);
                result = Err(r);
            }
            return result;
        }
        self.follow(alpha);
        Ok(())
    }

    /// Raises `reflex`: the motion ends and the joints hold where they measure.
    fn stop_with(&mut self, reflex: Reflex) {
        self.reflex = Some(reflex);
        self.in_motion = false;
        if self.plant.is_some() {
            self.q_c = self.q;
            self.commanded = self.measured;
        }
    }

    fn accept(&mut self, command: Option<(MotionCommand, u64)>) -> Result<(), Reflex> {
        if self.faults.reflex_due(self.motion_time_s) {
            return Err(Reflex::CartesianReflex);
        }
        let Some((command, stamp)) = command else {
            self.lost_in_a_row += 1;
            if self.lost_in_a_row >= MAX_LOST_IN_A_ROW {
                return Err(Reflex::CommunicationConstraintsViolation);
            }
            return Ok(());
        };
        let cycles = self.last_stamp.map_or(1, |last| stamp - last);
        let dt = cycles as f64 * CYCLE_S;
        self.joint_motion = matches!(
            command,
            MotionCommand::JointPosition(_) | MotionCommand::JointVelocity(_)
        );
        match command {
            MotionCommand::CartesianPose(pose, elbow) => self.accept_pose(&pose, elbow, dt)?,
            MotionCommand::CartesianVelocity(twist, elbow) => {
                let pose = integrate(&self.commanded, &twist, dt);
                self.accept_pose(&pose, elbow, dt)?
            }
            MotionCommand::JointPosition(q) => self.accept_joints(&q, dt)?,
            MotionCommand::JointVelocity(dq) => {
                let q = std::array::from_fn(|i| self.q_c[i] + dq[i] * dt);
                self.accept_joints(&q, dt)?
            }
        }
        self.last_stamp = Some(stamp);
        self.lost_in_a_row = 0;
        Ok(())
    }

    /// A Cartesian command: checked in Cartesian space, then turned into joints with the elbow
    /// held (or as commanded) and checked per joint.
    fn accept_pose(
        &mut self,
        pose: &Isometry3<f64>,
        elbow: Option<f64>,
        dt: f64,
    ) -> Result<(), Reflex> {
        let finite = pose
            .translation
            .vector
            .iter()
            .chain(pose.rotation.coords.iter())
            .chain(elbow.iter())
            .all(|x| x.is_finite());
        if !finite {
            return Err(Reflex::CartesianPositionMotionGeneratorInvalidFrame);
        }
        self.monitor.observe(pose, dt).map_err(|v| v.reflex())?;
        if self.model == Model::Cartesian {
            self.commanded = *pose;
            return Ok(());
        }
        let elbow = elbow.unwrap_or(self.elbow);
        let q = kinematics::inverse(pose, elbow, &self.q_c, &self.flange_to_tcp).map_err(|e| {
            // As the robot's log says why it stopped (a rare event, off the client's path).
            let p = pose.translation.vector;
            tracing::warn!(
                "simulated Panda: the command at [{:.4}, {:.4}, {:.4}] m has no joint solution \
                 from q = {:.3?}: {e}",
                p.x,
                p.y,
                p.z,
                self.q_c
            );
            Reflex::CartesianMotionGeneratorJointPositionLimitsViolation
        })?;
        self.joint_monitor.observe(&q, dt).map_err(|v| {
            // As the robot's log says why it stopped (a rare event, off the client's path).
            let what = v.derivative.map_or("position", |d| match d {
                Derivative::Velocity => "velocity",
                Derivative::Acceleration => "acceleration",
                Derivative::Jerk => "jerk",
            });
            tracing::warn!(
                "simulated Panda: the command's joint {} broke its {what} limit ({:.3}) at q = \
                 {:.3?} (from {:.3?})",
                v.joint + 1,
                v.value,
                q,
                self.q_c
            );
            v.reflex(JointSource::CartesianMotion)
        })?;
        self.elbow = elbow;
        self.commanded = *pose;
        self.q_c = q;
        Ok(())
    }

    /// A joint command: checked per joint; the commanded pose is its forward kinematics.
    fn accept_joints(&mut self, q: &Joints, dt: f64) -> Result<(), Reflex> {
        self.joint_monitor
            .observe(q, dt)
            .map_err(|v| v.reflex(JointSource::JointMotion))?;
        self.q_c = *q;
        self.commanded = kinematics::forward(q, &self.flange_to_tcp);
        // The Cartesian differences only report the twist here (the robot does not hold a
        // joint motion to the Cartesian limits).
        let _ = self.monitor.observe(&self.commanded, dt);
        Ok(())
    }

    /// The joints follow their command — with the first-order lag, or as the plant's joint
    /// controller drives them — and the measured pose is where they put the TCP; at Cartesian
    /// level the pose follows its command with the lag. Returns the plant's contact reflex.
    fn follow(&mut self, alpha: f64) -> Option<Reflex> {
        if let Some(plant) = &mut self.plant {
            let (dq_d, _) = if self.in_motion {
                self.joint_monitor.rates()
            } else {
                ([0.0; 7], [0.0; 7])
            };
            let target = JointTarget {
                q: self.q_c,
                dq: dq_d,
            };
            let reading = plant.step(&target, self.gripper.drive(), self.time_s);
            self.q = reading.q;
            self.dq = reading.dq;
            self.gripper.measure(reading.gripper_width_m);
            self.measured = kinematics::forward(&self.q, &self.flange_to_tcp);
            self.reading = Some(reading);
            // The robot names a collision by the motion it stopped.
            return reading.collision.then_some(if self.joint_motion {
                Reflex::JointReflex
            } else {
                Reflex::CartesianReflex
            });
        }
        if self.model == Model::Cartesian {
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
            return None;
        }
        for ((q, dq), q_c) in self.q.iter_mut().zip(&mut self.dq).zip(&self.q_c) {
            let step = alpha * (q_c - *q);
            *q += step;
            *dq = step / CYCLE_S;
        }
        self.measured = kinematics::forward(&self.q, &self.flange_to_tcp);
        None
    }
}

/// `pose` moved by `twist` (base frame) for `dt` seconds.
fn integrate(pose: &Isometry3<f64>, twist: &[f64; 6], dt: f64) -> Isometry3<f64> {
    let v = Vector3::new(twist[0], twist[1], twist[2]) * dt;
    let w = Vector3::new(twist[3], twist[4], twist[5]) * dt;
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + v),
        UnitQuaternion::from_scaled_axis(w) * pose.rotation,
    )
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

    /// A smooth rest-to-rest profile from 0 to 1 over `n` cycles (cosine).
    fn smooth(k: u64, n: u64) -> f64 {
        0.5 - 0.5 * (std::f64::consts::PI * (k.min(n) as f64) / n as f64).cos()
    }

    #[test]
    fn the_joints_put_the_tcp_where_the_pose_says_throughout_a_cartesian_motion() {
        let mut sim = SimPanda::with_joints(&SimArmConfig::default());
        let start = sim.commanded();
        let f = sim.flange_to_tcp();
        sim.begin_motion().unwrap();
        let n = 1500;
        for k in 1..=n + 100 {
            let u = smooth(k, n);
            let pose = Isometry3::from_parts(
                (start.translation.vector + Vector3::new(0.15, -0.1, -0.2) * u).into(),
                UnitQuaternion::from_scaled_axis(Vector3::z() * 0.5 * u) * start.rotation,
            );
            sim.tick(Some(&pose)).unwrap();
            let j = sim.joints();
            let fk = kinematics::forward(&j.q, &f);
            assert!((fk.translation.vector - sim.measured().translation.vector).norm() < 1e-12);
            let fk_d = kinematics::forward(&j.q_d, &f);
            assert!((fk_d.translation.vector - pose.translation.vector).norm() < 1e-10);
            assert!(fk_d.rotation.angle_to(&pose.rotation) < 1e-10);
            assert_eq!(j.q_d[2], 0.0, "the elbow is held");
        }
        let j = sim.joints();
        assert!(j.dq.iter().all(|v| v.abs() < 1e-6), "at rest: {:?}", j.dq);
    }

    #[test]
    fn a_joint_motion_moves_the_pose_by_forward_kinematics_and_a_cartesian_one_follows() {
        let mut sim = SimPanda::with_joints(&SimArmConfig::default());
        let q0 = sim.joints().q;
        sim.begin_motion().unwrap();
        let n = 1000;
        let mut stamp = 0;
        for k in 1..=n + 200 {
            let mut q = q0;
            q[0] += 0.4 * smooth(k, n);
            q[3] -= 0.3 * smooth(k, n);
            stamp += 1;
            sim.tick_stamped(Some((MotionCommand::JointPosition(q), stamp)))
                .unwrap();
        }
        sim.end_motion();
        let j = sim.joints();
        assert!((j.q[0] - (q0[0] + 0.4)).abs() < 1e-9 && (j.q[3] - (q0[3] - 0.3)).abs() < 1e-9);
        let fk = kinematics::forward(&j.q, &sim.flange_to_tcp());
        assert!((fk.translation.vector - sim.measured().translation.vector).norm() < 1e-12);
        // A Cartesian motion from there starts at rest where the joints are.
        sim.begin_motion().unwrap();
        let start = sim.commanded();
        for k in 1..=500 {
            let pose = Isometry3::translation(0.0, 0.0, 0.05 * smooth(k, 400)) * start;
            sim.tick(Some(&pose)).unwrap();
        }
        assert!((sim.measured().translation.z - (start.translation.z + 0.05)).abs() < 1e-6);
    }

    #[test]
    fn joint_limits_raise_the_robots_reflexes() {
        let mut sim = SimPanda::with_joints(&SimArmConfig::default());
        let mut q = sim.joints().q;
        q[3] = 0.0; // joint 4's upper limit is −0.0698
        sim.begin_motion().unwrap();
        assert_eq!(
            sim.tick_stamped(Some((MotionCommand::JointPosition(q), 1))),
            Err(Reflex::JointMotionGeneratorPositionLimitsViolation)
        );
        sim.recover();
        // An elbow past joint 3's limit, commanded with an unchanged pose.
        sim.begin_motion().unwrap();
        let pose = sim.commanded();
        assert_eq!(
            sim.tick_stamped(Some((MotionCommand::CartesianPose(pose, Some(3.0)), 1))),
            Err(Reflex::CartesianMotionGeneratorJointPositionLimitsViolation)
        );
        sim.recover();
        // A joint velocity jump.
        sim.begin_motion().unwrap();
        let mut dq = [0.0; 7];
        dq[6] = 3.0;
        assert_eq!(
            sim.tick_stamped(Some((MotionCommand::JointVelocity(dq), 1))),
            Err(Reflex::JointMotionGeneratorVelocityLimitsViolation)
        );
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
            sim.tick_stamped(Some((MotionCommand::CartesianPose(at(stamp), None), stamp)))
                .unwrap();
        }
        assert!(stamp > 390);
        // Judged by arrival instead, the late commands would look like velocity jumps.
        assert!(sim.reflex().is_none());
    }
}
