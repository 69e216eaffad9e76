//! The full soak: a million cycles (about 17 minutes of arm time) of the served controller
//! under a random sidecar that is killed and restarted at random; prints the figures.
//!
//! `cargo run --release -p osil-tests --example soak -- [CYCLES] [SEED]`

use std::path::Path;

use osil_shared::config::{load_toml, ControllerConfig};
use osil_tests::soak::{run_soak, SoakOptions};

fn main() {
    let mut args = std::env::args().skip(1);
    let cycles = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let seed = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let config: ControllerConfig =
        load_toml(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml"))
            .expect("config/mock.toml");
    let t0 = std::time::Instant::now();
    let r = run_soak(&config, SoakOptions { cycles, seed });
    println!(
        "soak: {} cycles, seed {seed}, {:.1} s wall",
        r.cycles,
        t0.elapsed().as_secs_f64()
    );
    println!("commands sent by kind: {:?}", r.commands_by_kind);
    println!("commands refused by the decoder: {}", r.commands_refused);
    println!("corrections sent by class: {:?}", r.corrections_by_class);
    println!(
        "corrections applied {}, refused by reason: {:?}",
        r.corrections_accepted, r.corrections_refused_by
    );
    println!(
        "sidecar killed {} times; watchdog braked {} times",
        r.sidecar_kills, r.watchdog_trips
    );
    println!(
        "limit violations (finite differences) {}, outside workspace {}, reflexes {}",
        r.violations, r.outside_workspace, r.reflexes
    );
    if let Some(v) = &r.first_violation {
        println!("first violation: {v}");
    }
    println!(
        "resident memory after warm-up {} KiB, at the end {} KiB",
        r.rss_start_kib, r.rss_end_kib
    );
}
