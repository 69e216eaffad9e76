//! The `mock` backend: the simulated Panda driven by our own 1 kHz loop, woken at absolute
//! millisecond deadlines (or back to back with `pacing = "fast"`, or up to the sidecar's grant
//! on the virtual clock).

use std::sync::Arc;
use std::time::Duration;

use osil_shared::config::{Pacing, SimArmConfig};

use super::gripper::{Gripper, GripperLink, MockGripper};
use super::sim_panda::SimPanda;
use super::{Arm, ArmError, ArmState, CycleHandler, CycleOutput};
use crate::motion::generator::MAX_CATCH_UP_CYCLES;
use crate::profile::{CycleRecorder, CycleSample};
use crate::rt::{now_ns, sleep_until, VirtualClock};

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
        let sim = SimPanda::new(config);
        let gripper: Box<dyn Gripper> =
            Box::new(MockGripper::new(sim.gripper(), Duration::from_secs(10)));
        Self {
            sim,
            pacing: config.pacing,
            gripper: Some(gripper),
            clock: None,
            gripper_link: None,
        }
    }

    /// A mock arm on the virtual clock `clock` (`pacing = "virtual"`).
    pub fn on_virtual_clock(config: &SimArmConfig, clock: Arc<VirtualClock>) -> Self {
        Self {
            clock: Some(clock),
            ..Self::new(config)
        }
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
        Ok(self.sim.state())
    }

    fn control(
        &mut self,
        handler: &mut dyn CycleHandler,
        recorder: &mut CycleRecorder,
    ) -> Result<(), ArmError> {
        self.sim.begin_motion().map_err(|r| ArmError::Reflex {
            reflexes: vec![r],
            detail: "arm is in reflex".into(),
        })?;
        handler.on_start(&self.sim.state());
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
            let state = self.sim.state();
            let output = handler.on_cycle(&state, elapsed);
            let compute = now_ns() - woke;
            let (pose, finish) = match output {
                CycleOutput::Continue(p) => (p, false),
                CycleOutput::Finish(p) => (p, true),
            };
            let lost = self.sim.faults().lose_cycle();
            let ticked = self.sim.tick((!lost).then_some(&pose));
            if let Some(link) = &self.gripper_link {
                link.serve_in_cycle(&self.sim.gripper());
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
            elapsed = 1;
            if realtime {
                // Deadlines missed while this cycle ran: the arm lives through them without a
                // command, and the next cycle catches up (bounded, like the Franka's tolerance).
                let now = now_ns();
                while now >= deadline + PERIOD_NS && elapsed < MAX_CATCH_UP_CYCLES {
                    deadline += PERIOD_NS;
                    elapsed += 1;
                    if let Err(r) = self.sim.tick(None) {
                        return Err(ArmError::Reflex {
                            reflexes: vec![r],
                            detail: "cycles missed".into(),
                        });
                    }
                }
            }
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
