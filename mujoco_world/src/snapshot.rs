//! The world's state between the two processes: the controller's plant publishes a
//! [`WorldSnapshot`] after every physics cycle on `osil/<instance>/sim/world`; the sidecar's
//! copy of the scene takes the newest and stands exactly as the robot's world stands.

use std::cell::RefCell;

use osil_shared::ipc::{self, Link, Publisher, WorldSnapshot, WORLD_STATE, WORLD_STATE_LEN};

use crate::error::MujocoError;
use crate::model::SceneData;

/// The snapshot of `data` (with the smudge's `erased` cells) at the arm's clock `arm_time_s`.
pub fn capture(data: &SceneData, seq: u64, arm_time_s: f64, erased: u64) -> WorldSnapshot {
    let (qpos, qvel) = (data.qpos(), data.qvel());
    let mut snapshot = WorldSnapshot {
        seq,
        arm_time_s,
        nq: qpos.len().min(WORLD_STATE_LEN) as u32,
        nv: qvel.len().min(WORLD_STATE_LEN) as u32,
        qpos: [0.0; WORLD_STATE_LEN],
        qvel: [0.0; WORLD_STATE_LEN],
        erased,
    };
    snapshot.qpos[..snapshot.nq as usize].copy_from_slice(&qpos[..snapshot.nq as usize]);
    snapshot.qvel[..snapshot.nv as usize].copy_from_slice(&qvel[..snapshot.nv as usize]);
    snapshot
}

/// Whether a scene fits in a snapshot.
pub fn fits(data: &SceneData) -> bool {
    data.qpos().len() <= WORLD_STATE_LEN && data.qvel().len() <= WORLD_STATE_LEN
}

/// Puts `data` in the snapshot's state and computes its kinematics (every body's pose) and
/// its contacts.
pub fn apply(snapshot: &WorldSnapshot, data: &mut SceneData) -> Result<(), MujocoError> {
    let (nq, nv) = (snapshot.nq as usize, snapshot.nv as usize);
    let (model_nq, model_nv) = (data.qpos().len(), data.qvel().len());
    if nq != model_nq || nv != model_nv {
        return Err(MujocoError::Snapshot {
            nq,
            nv,
            model_nq,
            model_nv,
        });
    }
    data.qpos_mut().copy_from_slice(&snapshot.qpos[..nq]);
    data.qvel_mut().copy_from_slice(&snapshot.qvel[..nv]);
    data.forward();
    Ok(())
}

thread_local! {
    /// The publishing thread's own link and publisher (iceoryx2's inter-process ports stay on
    /// the thread that made them), by instance.
    static PUBLISHER: RefCell<Option<(String, Link, Publisher<WorldSnapshot>)>> =
        const { RefCell::new(None) };
}

/// Publishes `snapshot` on `instance`'s world topic from the calling thread (opening the
/// thread's publisher on first use).
pub fn publish(instance: &str, snapshot: WorldSnapshot) -> Result<(), MujocoError> {
    PUBLISHER.with(|cell| {
        let mut slot = cell.borrow_mut();
        if slot.as_ref().is_none_or(|(i, _, _)| i != instance) {
            let link = Link::open(instance, "osil-mujoco-world")
                .map_err(|e| MujocoError::Link(e.to_string()))?;
            let publisher = link
                .publisher(&WORLD_STATE)
                .map_err(|e| MujocoError::Link(e.to_string()))?;
            *slot = Some((instance.to_string(), link, publisher));
        }
        let (_, _, publisher) = slot.as_ref().expect("opened above");
        ipc::publish(publisher, snapshot).map_err(MujocoError::Link)?;
        Ok(())
    })
}
