//! The `fake-franka` backend: the wire-level fake Franka started in this process, driven
//! through the configured FCI client (libfranka-rs, or franka-rs) — the deployment code path
//! end to end on a machine with no robot.

use osil_fake_robot::fci::FakeFranka;
use osil_fake_robot::panda::SimPanda;
use osil_shared::config::{ControllerConfig, FrankaConfig, RealtimePolicy};

use super::{ArmError, BuiltArm, InProcessRobot};

impl InProcessRobot for FakeFranka {
    fn drain_round_trips_ns(&self) -> Vec<u64> {
        self.drain_round_trips()
    }
}

/// Starts the fake Franka on `[arm.fake_franka] bind` around `sim` and connects the
/// configured client to it (the arm and the Hand).
pub fn connect(config: &ControllerConfig, sim: SimPanda) -> Result<BuiltArm, ArmError> {
    let fake_cfg = &config.arm.fake_franka;
    let fake = FakeFranka::serving(fake_cfg, sim).map_err(|e| {
        ArmError::Connection(format!(
            "starting the fake Franka on {}:1337: {e}",
            fake_cfg.bind
        ))
    })?;
    let franka = FrankaConfig {
        address: fake_cfg.bind.clone(),
        realtime: RealtimePolicy::Ignore,
        // The fake serves the Hand on TCP 1338 beside the arm: the gripper goes over the wire
        // through libfranka-rs too.
        gripper: true,
        cutoff_frequency_hz: 1000.0,
    };
    let arm = super::connect_franka(config.arm.client, &franka, "fake-franka")?;
    Ok(BuiltArm {
        arm,
        robot: Some(Box::new(fake)),
    })
}
