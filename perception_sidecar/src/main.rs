//! `perception_sidecar`: the perception process's command line (commands arrive with the
//! alignment, link and sequencer work).

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "perception_sidecar {}: no commands yet (alignment, link and sequencer come next)",
        env!("CARGO_PKG_VERSION")
    );
    ExitCode::from(2)
}
