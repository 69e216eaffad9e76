//! The two FCI clients side by side on the fake Franka, measured in the same run: heap
//! operations per control cycle on the control thread (the client's own work around our
//! allocation-free cycle) and state → command on the wire (the fake stamps each state it sends
//! and each command it receives). libfranka-rs speaks protocol 5; franka-rs is run against a
//! Panda (protocol 5, its fallback) and an FR3 (protocol 10). Each run is a 2 s, 5 cm
//! rest-to-rest motion at the robot's pace (no lock-step).
//!
//! `cargo bench -p rt_controller --bench fci_clients [-- --runs R]`

#[path = "../tests/counting/mod.rs"]
mod counting;

use hdrhistogram::Histogram;
use nalgebra::Isometry3;
use osil_fake_robot::fci::FakeFranka;
use osil_shared::config::{
    load_toml, ControllerConfig, FakeFrankaConfig, FrankaClient, FrankaConfig, RealtimePolicy,
};
use rt_controller::arm::{connect_franka, ArmState, CycleHandler, CycleOutput};
use rt_controller::profile::sample_ring;

/// Cycles of the motion (2 s).
const MOTION_CYCLES: u64 = 2000;

/// A cosine rest-to-rest motion 5 cm along x; counts heap operations on this thread from the
/// client's first callback to the last command.
struct Sweep {
    start: Isometry3<f64>,
    cycles: u64,
    /// This thread's heap operations before the first callback.
    heap_ops_before: u64,
}

impl CycleHandler for Sweep {
    fn on_start(&mut self, state: &ArmState) {
        self.start = state.commanded;
        self.heap_ops_before = counting::counted();
        counting::arm(true);
    }

    fn on_cycle(&mut self, _state: &ArmState, elapsed_cycles: u32) -> CycleOutput {
        self.cycles += u64::from(elapsed_cycles);
        let k = self.cycles.min(MOTION_CYCLES) as f64 / MOTION_CYCLES as f64;
        let u = 0.5 - 0.5 * (std::f64::consts::PI * k).cos();
        let pose = Isometry3::translation(0.05 * u, 0.0, 0.0) * self.start;
        if self.cycles >= MOTION_CYCLES + 50 {
            counting::arm(false);
            CycleOutput::Finish(pose)
        } else {
            CycleOutput::Continue(pose)
        }
    }
}

/// One run: heap operations per cycle and the wire's state → command samples (µs).
fn run(
    client: FrankaClient,
    protocol: u16,
    address: &str,
    config: &ControllerConfig,
) -> (f64, Vec<u64>) {
    let fake_config = FakeFrankaConfig {
        bind: address.into(),
        server_version: protocol,
        lockstep: false,
    };
    let fake = FakeFranka::start_with(&fake_config, &config.arm.sim).unwrap();
    let franka = FrankaConfig {
        address: address.into(),
        realtime: RealtimePolicy::Ignore,
        gripper: false,
        cutoff_frequency_hz: 1000.0,
    };
    let (ops, cycles) = std::thread::spawn(move || {
        let mut arm = connect_franka(client, &franka, "bench").unwrap();
        let (mut recorder, _samples) = sample_ring(1 << 14);
        let mut sweep = Sweep {
            start: Isometry3::identity(),
            cycles: 0,
            heap_ops_before: 0,
        };
        arm.control(&mut sweep, &mut recorder).unwrap();
        (counting::counted() - sweep.heap_ops_before, sweep.cycles)
    })
    .join()
    .unwrap();
    let round_trips = fake
        .drain_round_trips()
        .iter()
        .map(|ns| ns / 1000)
        .collect();
    (ops as f64 / cycles as f64, round_trips)
}

fn main() {
    let runs = std::env::args()
        .skip_while(|a| a != "--runs")
        .nth(1)
        .and_then(|r| r.parse().ok())
        .unwrap_or(3usize);
    let config: ControllerConfig =
        load_toml(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml"))
            .unwrap();
    let clients = [
        (FrankaClient::LibfrankaRs, 5),
        (FrankaClient::FrankaRs, 5),
        (FrankaClient::FrankaRs, 10),
    ];
    println!("FCI clients on the fake Franka, {runs} runs of a {MOTION_CYCLES}-cycle motion each");
    println!(
        "{:<14} {:>8} {:>16} {:>10} {:>10} {:>10} {:>10}",
        "client", "protocol", "heap ops/cycle", "s→c p50", "p90", "p99", "max (µs)"
    );
    let mut p50s = Vec::new();
    for (k, (client, protocol)) in clients.into_iter().enumerate() {
        let mut histogram = Histogram::<u64>::new(3).unwrap();
        let mut ops = Vec::new();
        for r in 0..runs {
            let address = format!("127.0.{}.{}", 60 + k, 10 + r);
            let (per_cycle, round_trips) = run(client, protocol, &address, &config);
            ops.push(per_cycle);
            for us in round_trips {
                histogram.record(us.max(1)).unwrap();
            }
        }
        ops.sort_by(f64::total_cmp);
        let q = |p: f64| histogram.value_at_quantile(p);
        p50s.push(q(0.5));
        println!(
            "{:<14} {:>8} {:>16.2} {:>10} {:>10} {:>10} {:>10}",
            client.name(),
            protocol,
            ops[ops.len() / 2],
            q(0.5),
            q(0.9),
            q(0.99),
            histogram.max()
        );
    }
    println!(
        "state → command p50, franka-rs / libfranka-rs: {:.2} (protocol 5), {:.2} (protocol 10)",
        p50s[1] as f64 / p50s[0] as f64,
        p50s[2] as f64 / p50s[0] as f64
    );
}
