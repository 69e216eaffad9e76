//! A `rt_controller serve` process with its own link instance and a temporary config, and a
//! sidecar's link to it.

use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use nalgebra::Isometry3;
use osil_shared::ipc::RobotState;
use osil_shared::se3::isometry_from_franka;
use perception_sidecar::controller_process::{read_table, Role};
pub use perception_sidecar::controller_process::{set, ControllerProcess};
use perception_sidecar::link::SidecarLink;

use crate::binary;

static STARTED: AtomicU32 = AtomicU32::new(0);

/// `config/mock.toml` with `edits` applied to the TOML tree and a fresh link instance.
pub fn mock_config(edits: impl FnOnce(&mut toml::Table)) -> toml::Table {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut table = read_table(&repo.join("config/mock.toml")).unwrap();
    let n = STARTED.fetch_add(1, Ordering::Relaxed);
    let instance = format!("test-{}-{n}", std::process::id());
    set(&mut table, &["link"], "instance", instance.into());
    edits(&mut table);
    table
}

/// Starts `rt_controller serve` on `config/mock.toml` with `edits`, in a temporary directory.
pub fn start_controller(edits: impl FnOnce(&mut toml::Table)) -> ControllerProcess {
    let table = mock_config(edits);
    let instance = table["link"]["instance"].as_str().unwrap().to_string();
    let dir = std::env::temp_dir().join(format!("osil-{instance}"));
    let role = Role::Serve {
        profile: false,
        echo: false,
    };
    ControllerProcess::start(&binary("rt_controller"), &table, &dir, role).unwrap()
}

/// Starts `rt_controller record` (read only) on `config/mock.toml` with `edits`.
pub fn start_recording_controller(edits: impl FnOnce(&mut toml::Table)) -> ControllerProcess {
    let table = mock_config(edits);
    let instance = table["link"]["instance"].as_str().unwrap().to_string();
    let dir = std::env::temp_dir().join(format!("osil-{instance}"));
    ControllerProcess::start(&binary("rt_controller"), &table, &dir, Role::Record).unwrap()
}

/// A sidecar's link to `controller` and the first state it publishes; panics with the
/// controller's log if none comes within 30 s (a busy machine starts slowly).
pub fn connect(controller: &ControllerProcess) -> (SidecarLink, RobotState) {
    let mut link = SidecarLink::connect(&controller.instance).unwrap();
    let state = link
        .wait_for_controller(Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("{e}\n{}", controller.log_text()));
    (link, state)
}

/// The pose `state` measured, `O_T_EE`.
pub fn measured(state: &RobotState) -> Isometry3<f64> {
    isometry_from_franka(&state.o_t_ee).unwrap()
}

/// The pose `state` commanded, `O_T_EE_c`.
pub fn commanded(state: &RobotState) -> Isometry3<f64> {
    isometry_from_franka(&state.o_t_ee_c).unwrap()
}
