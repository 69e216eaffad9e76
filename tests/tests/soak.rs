//! The soak: a million cycles for each of three seeds (seconds of wall time; `cargo run
//! --release -p osil-tests --example soak -- CYCLES SEED` prints its figures). Whatever the
//! random sidecar sends and however often it dies, no commanded pose breaks the configured
//! limits by finite differences, none leaves the workspace, and the simulated robot raises no
//! reflex.

use std::path::Path;

use osil_shared::config::{load_toml, ControllerConfig};
use osil_tests::soak::{run_soak, SoakOptions};

#[test]
fn random_commands_corrections_and_sidecar_deaths_never_break_a_limit() {
    let config: ControllerConfig =
        load_toml(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml")).unwrap();
    for seed in [1, 2, 3] {
        let report = run_soak(
            &config,
            SoakOptions {
                cycles: 1_000_000,
                seed,
            },
        );
        assert_eq!(report.violations, 0, "seed {seed}: {report:?}");
        assert_eq!(report.outside_workspace, 0, "seed {seed}: {report:?}");
        assert_eq!(report.reflexes, 0, "seed {seed}: {report:?}");
        // The soak exercised what it claims to.
        assert!(report.corrections_accepted > 0, "{report:?}");
        assert!(report.corrections_refused_by.len() >= 4, "{report:?}");
        assert!(report.commands_refused > 0, "{report:?}");
    }
}
