//! A simulated run's controller brought up: `rt_controller serve` started as a child with a
//! config, and the link to it once it publishes its state.

use std::path::Path;
use std::time::Duration;

use crate::controller_process::{controller_binary, ControllerProcess, ProcessError, Role};
use crate::link::{LinkClientError, SidecarLink};

/// How long a starting controller may take to publish its first state (it may load a MuJoCo
/// scene first).
const COMING_UP: Duration = Duration::from_secs(30);

/// Why the controller did not come up.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// It could not be started.
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkClientError),
    /// It started and did not serve.
    #[error("the controller did not come up: {source}; its log:\n{log}")]
    Down {
        /// What the link saw.
        source: LinkClientError,
        /// The controller's log.
        log: String,
    },
}

/// Starts `rt_controller serve` with `config` in `dir` (its profile there when `profile`) and
/// connects to it.
pub fn serve(
    config: &toml::Table,
    dir: &Path,
    profile: bool,
) -> Result<(ControllerProcess, SidecarLink), ServeError> {
    let role = Role::Serve {
        profile,
        echo: false,
    };
    let controller = ControllerProcess::start(&controller_binary()?, config, dir, role)?;
    let mut link = SidecarLink::connect(&controller.instance)?;
    link.wait_for_controller(COMING_UP)
        .map_err(|source| ServeError::Down {
            source,
            log: controller.log_text(),
        })?;
    Ok((controller, link))
}
