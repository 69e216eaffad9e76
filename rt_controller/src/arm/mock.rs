//! The `mock` backend: the simulated Panda driven by our own 1 kHz loop, woken at absolute
//! millisecond deadlines (or back to back with `pacing = "fast"`, or up to the sidecar's grant
//! on the virtual clock).

use std::sync::Arc;
use std::time::Duration;

use osil_fake_robot::hand::SimGripper;
use osil_fake_robot::panda::SimPanda;
use osil_shared::config::{Pacing, SimArmConfig};

use super::gripper::{Gripper, GripperLink, GRASP_FORCE_N, GRIPPER_SPEED_M_S};
use super::{Arm, ArmError, ArmState, CycleHandler, CycleOutput};
use crate::motion::generator::MAX_CATCH_UP_CYCLES;
use crate::profile::{CycleRecorder, CycleSample};
use crate::rt::{now_ns, sleep_until, Clock, VirtualClock};

const PERIOD_NS: u64 = 1_000_000;

/// The in-process simulated arm.
pub struct MockArm {
    sim: SimPanda,
    pacing: Pacing,
    gripper: Option<Box<dyn Gripper>>,
    clock: Option<Arc<VirtualClock>>,
    /// On the virtual clock the cycle itself serves gripper requests (a gripper thread on
    /// the wall clock would make the outcome depend on thread timing).
    gripper_link: Option<Arc<GripperLink>>,
}

impl MockArm {
    /// A mock arm from the `[arm.sim]` settings.
    pub fn new(config: &SimArmConfig) -> Self {
        Self::around(SimPanda::new(config), config, &Clock::Monotonic)
    }

    /// A mock arm on the virtual clock `clock` (`pacing = "virtual"`).
    pub fn on_virtual_clock(config: &SimArmConfig, clock: Arc<VirtualClock>) -> Self {
        Self::around(SimPanda::new(config), config, &Clock::Virtual(clock))
    }

    /// The mock arm driving `sim` (at Cartesian level, with its joints, or in a physics
    /// plant) on `clock`, paced by `config.pacing` on the wall clock.
    pub fn around(sim: SimPanda, config: &SimArmConfig, clock: &Clock) -> Self {
        let gripper: Box<dyn Gripper> =
            Box::new(MockGripper::new(sim.gripper(), Duration::from_secs(10)));
        Self {
            sim,
            pacing: config.pacing,
            gripper: Some(gripper),
            clock: match clock {
                Clock::Virtual(v) => Some(v.clone()),
                Clock::Monotonic => None,
            },
            gripper_link: None,
        }
    }

    /// The state the controller reads.
    fn state(&self) -> ArmState {
        ArmState {
            pose: self.sim.measured(),
            commanded: self.sim.commanded(),
            gripper_width_m: self.sim.hand().width_m(),
            time_s: self.sim.time_s(),
            joints: self.sim.reports_joints().then(|| self.sim.joints().q_d),
        }
    }

    /// On the virtual clock the cycle serves the gripper link itself: starts the next request
    /// on the hand and reports its width (wait-free).
    fn serve_gripper(link: &GripperLink, hand: &SimGripper) {
        if let Some(request) = link.next_request() {
            if request.grasp {
                hand.grasp(request.width_m, GRIPPER_SPEED_M_S, GRASP_FORCE_N);
            } else {
                hand.command(request.width_m, GRIPPER_SPEED_M_S);
            }
        }
        link.report_from_cycle(hand.width_m(), hand.is_idle());
    }

    /// Deadlines missed while a cycle ran: the arm lives through them without a command, and
    /// the next cycle catches up (bounded, like the Franka's tolerance); returns the cycles
    /// the next one covers.
    fn catch_up(&mut self, deadline: &mut u64) -> Result<u32, ArmError> {
        let mut elapsed = 1;
        let now = now_ns();
        while now >= *deadline + PERIOD_NS && elapsed < MAX_CATCH_UP_CYCLES {
            *deadline += PERIOD_NS;
            elapsed += 1;
            if let Err(r) = self.sim.tick(None) {
                return Err(ArmError::Reflex {
                    reflexes: vec![r],
                    detail: "cycles missed".into(),
                });
            }
        }
        Ok(elapsed)
    }

    fn busy_wait(d: Duration) {
        let until = now_ns() + d.as_nanos() as u64;
        while now_ns() < until {
            std::hint::spin_loop();
        }
    }
}

impl Arm for MockArm {
    fn name(&self) -> &'static str {
        "mock"
    }

    fn read_state(&mut self) -> Result<ArmState, ArmError> {
        Ok(self.state())
    }

    // Long because it is the 1 kHz cycle itself (wait, read, compute, command, record, catch up),
    // kept in one body so that the real-time path reads top to bottom; the catch-up after missed
    // deadlines is `catch_up`.
    fn control(
        &mut self,
        handler: &mut dyn CycleHandler,
        recorder: &mut CycleRecorder,
    ) -> Result<(), ArmError> {
        self.sim.begin_motion().map_err(|r| ArmError::Reflex {
            reflexes: vec![r],
            detail: "arm is in reflex".into(),
        })?;
        handler.on_start(&self.state());
        let realtime = self.pacing == Pacing::Realtime && self.clock.is_none();
        let mut deadline = now_ns() + PERIOD_NS;
        let mut elapsed = 1u32;
        loop {
            if realtime {
                sleep_until(deadline);
            }
            if let Some(clock) = &self.clock {
                clock.wait_for_grant();
            }
            if let Some(delay) = self.sim.faults().late_cycle() {
                Self::busy_wait(delay);
            }
            let woke = now_ns();
            let lateness = if realtime {
                woke.saturating_sub(deadline)
            } else {
                0
            };
            let state = self.state();
            let output = handler.on_cycle(&state, elapsed);
            let compute = now_ns() - woke;
            let (pose, finish) = match output {
                CycleOutput::Continue(p) => (p, false),
                CycleOutput::Finish(p) => (p, true),
            };
            let lost = self.sim.faults().lose_cycle();
            let ticked = self.sim.tick((!lost).then_some(&pose));
            if let Some(link) = &self.gripper_link {
                Self::serve_gripper(link, self.sim.hand());
            }
            if let Some(clock) = &self.clock {
                clock.tick(PERIOD_NS);
            }
            recorder.record(CycleSample {
                start_ns: woke,
                wakeup_lateness_ns: lateness,
                compute_ns: compute,
                elapsed_cycles: elapsed,
            });
            if let Err(r) = ticked {
                return Err(ArmError::Reflex {
                    reflexes: vec![r],
                    detail: format!("at t = {:.3} s", state.time_s),
                });
            }
            if finish {
                self.sim.end_motion();
                return Ok(());
            }
            deadline += PERIOD_NS;
            elapsed = if realtime {
                self.catch_up(&mut deadline)?
            } else {
                1
            };
        }
    }

    fn recover(&mut self) -> Result<(), ArmError> {
        self.sim.recover();
        Ok(())
    }

    fn take_gripper(&mut self) -> Option<Box<dyn Gripper>> {
        self.gripper.take()
    }

    fn serve_gripper_in_cycle(&mut self, link: &Arc<GripperLink>) -> bool {
        if self.clock.is_none() {
            return false;
        }
        self.gripper_link = Some(link.clone());
        self.gripper = None;
        true
    }
}

/// The [`Gripper`] of the mock arm on the wall clock: commands the [`SimGripper`] and waits
/// for it.
pub struct MockGripper {
    hand: Arc<SimGripper>,
    timeout: Duration,
}

impl MockGripper {
    /// A gripper driving `hand`; a motion that takes longer than `timeout` fails.
    pub fn new(hand: Arc<SimGripper>, timeout: Duration) -> Self {
        Self { hand, timeout }
    }

    fn wait(&self) -> Result<(), ArmError> {
        let start = std::time::Instant::now();
        while !self.hand.is_idle() {
            if start.elapsed() > self.timeout {
                return Err(ArmError::Other("gripper motion timed out".into()));
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok(())
    }
}

impl Gripper for MockGripper {
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError> {
        self.hand.command(width_m, speed_m_s);
        self.wait()
    }

    fn grasp(&mut self, width_m: f64, speed_m_s: f64, force_n: f64) -> Result<bool, ArmError> {
        // The bare mock has no objects (the fingers close to the requested width); under a
        // physics plant they squeeze what stops them.
        self.hand.grasp(width_m, speed_m_s, force_n);
        self.wait()?;
        Ok(true)
    }

    fn width(&mut self) -> Result<f64, ArmError> {
        Ok(self.hand.width_m())
    }
}
