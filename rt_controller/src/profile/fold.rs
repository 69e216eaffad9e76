//! Folding cycle samples into HDR histograms and a downsampled time series.

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use hdrhistogram::Histogram;
use serde::Serialize;

use super::{CycleSample, SampleSource};

/// Width of one time-series bucket (ns): the plot shows each bucket's worst cycle.
const BUCKET_NS: u64 = 10_000_000;
/// The control period (ns).
const PERIOD_NS: u64 = 1_000_000;

/// The percentiles every latency figure reports (µs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p99_9: f64,
    /// Largest value.
    pub max: f64,
}

impl Percentiles {
    /// Percentiles of a histogram recorded in nanoseconds, in microseconds.
    pub fn from_ns(h: &Histogram<u64>) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        Self {
            p50: us(0.5),
            p90: us(0.9),
            p99: us(0.99),
            p99_9: us(0.999),
            max: h.max() as f64 / 1000.0,
        }
    }
}

impl fmt::Display for Percentiles {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(
            f,
            "p50 {:8.2}  p90 {:8.2}  p99 {:8.2}  p99.9 {:8.2}  max {:9.2}",
            self.p50, self.p90, self.p99, self.p99_9, self.max
        )
    }
}

/// The latency report written as `latency.json` and printed at the end of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LatencyReport {
    /// Which arm backend ran.
    pub backend: String,
    /// Cycles recorded.
    pub cycles: u64,
    /// Cycles whose lateness plus compute exceeded the 1 ms period.
    pub overruns: u64,
    /// Control periods that passed without a cycle (lost or late cycles).
    pub lost_cycles: u64,
    /// Samples lost because the profiling ring was full.
    pub dropped_samples: u64,
    /// Time spent in the controller's cycle.
    pub cycle_compute_us: Percentiles,
    /// How late the cycle woke after its deadline (mock timer; 0 under libfranka's callback).
    pub wakeup_lateness_us: Percentiles,
    /// Fake/real arm: state packet sent → matching command received, measured on the wire.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_to_command_us: Option<Percentiles>,
    /// Heap allocations per cycle inside libfranka-rs, where measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub libfranka_allocations_per_cycle: Option<f64>,
    /// The link to the sidecar, when the controller served one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ipc: Option<IpcLatency>,
}

/// The iceoryx2 link's figures over a served run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IpcLatency {
    /// Commands received (replay chunks one by one).
    pub commands_received: u64,
    /// Commands refused before they reached the cycle.
    pub commands_refused: u64,
    /// Corrections received.
    pub corrections_received: u64,
    /// Corrections the cycle applied.
    pub corrections_accepted: u64,
    /// Corrections the cycle refused.
    pub corrections_rejected: u64,
    /// Robot states published.
    pub states_published: u64,
    /// Robot states lost because the link thread fell behind.
    pub states_dropped: u64,
    /// Sidecar publishes a correction → the link thread takes it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correction_transport_us: Option<Percentiles>,
    /// Sidecar publishes a correction → the first cycle commanding toward it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correction_to_command_us: Option<Percentiles>,
    /// A cycle → its robot state published on the link.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state_publish_us: Option<Percentiles>,
}

impl fmt::Display for LatencyReport {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        writeln!(
            f,
            "latency [{}]: {} cycles, {} overruns, {} lost cycles, {} dropped samples (µs)",
            self.backend, self.cycles, self.overruns, self.lost_cycles, self.dropped_samples
        )?;
        writeln!(f, "  cycle compute      {}", self.cycle_compute_us)?;
        write!(f, "  wake-up lateness   {}", self.wakeup_lateness_us)?;
        if let Some(s) = &self.state_to_command_us {
            write!(f, "\n  state → command    {s}")?;
        }
        if let Some(ipc) = &self.ipc {
            write!(
                f,
                "\n  link: {} commands ({} refused), {} corrections ({} applied, {} rejected), {} states published, {} dropped",
                ipc.commands_received,
                ipc.commands_refused,
                ipc.corrections_received,
                ipc.corrections_accepted,
                ipc.corrections_rejected,
                ipc.states_published,
                ipc.states_dropped
            )?;
            for (name, p) in [
                ("correction transport", &ipc.correction_transport_us),
                ("correction → command", &ipc.correction_to_command_us),
                ("state publish      ", &ipc.state_publish_us),
            ] {
                if let Some(p) = p {
                    write!(f, "\n  {name} {p}")?;
                }
            }
        }
        Ok(())
    }
}

/// One time-series bucket: the worst cycle in it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SeriesPoint {
    /// Bucket start since the first cycle (s).
    pub t_s: f64,
    /// Largest compute time in the bucket (µs).
    pub max_compute_us: f64,
    /// Largest wake-up lateness in the bucket (µs).
    pub max_lateness_us: f64,
}

/// Accumulates samples (on a normal thread).
pub struct LatencyFolder {
    compute: Histogram<u64>,
    lateness: Histogram<u64>,
    state_to_command: Histogram<u64>,
    cycles: u64,
    overruns: u64,
    lost_cycles: u64,
    first_ns: Option<u64>,
    series: Vec<SeriesPoint>,
}

impl Default for LatencyFolder {
    fn default() -> Self {
        let h =
            || Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid histogram bounds");
        Self {
            compute: h(),
            lateness: h(),
            state_to_command: h(),
            cycles: 0,
            overruns: 0,
            lost_cycles: 0,
            first_ns: None,
            series: Vec::new(),
        }
    }
}

impl LatencyFolder {
    /// Adds one cycle.
    pub fn add(&mut self, s: &CycleSample) {
        self.cycles += 1;
        self.compute.saturating_record(s.compute_ns.max(1));
        self.lateness.saturating_record(s.wakeup_lateness_ns.max(1));
        if s.wakeup_lateness_ns + s.compute_ns > PERIOD_NS {
            self.overruns += 1;
        }
        self.lost_cycles += u64::from(s.elapsed_cycles.saturating_sub(1));
        let first = *self.first_ns.get_or_insert(s.start_ns);
        let bucket = (s.start_ns.saturating_sub(first) / BUCKET_NS) as usize;
        if self.series.len() <= bucket {
            let t = |i: usize| (i as u64 * BUCKET_NS) as f64 * 1e-9;
            let from = self.series.len();
            self.series.extend((from..=bucket).map(|i| SeriesPoint {
                t_s: t(i),
                ..Default::default()
            }));
        }
        let p = &mut self.series[bucket];
        p.max_compute_us = p.max_compute_us.max(s.compute_ns as f64 / 1000.0);
        p.max_lateness_us = p.max_lateness_us.max(s.wakeup_lateness_ns as f64 / 1000.0);
    }

    /// Adds one wire-level state → command round trip (ns).
    pub fn add_state_to_command(&mut self, ns: u64) {
        self.state_to_command.saturating_record(ns.max(1));
    }

    /// The time series, one point per 10 ms.
    pub fn series(&self) -> &[SeriesPoint] {
        &self.series
    }

    /// The compute-time histogram (ns).
    pub fn compute_histogram(&self) -> &Histogram<u64> {
        &self.compute
    }

    /// The report so far.
    pub fn report(&self, backend: &str, dropped_samples: u64) -> LatencyReport {
        LatencyReport {
            backend: backend.to_string(),
            cycles: self.cycles,
            overruns: self.overruns,
            lost_cycles: self.lost_cycles,
            dropped_samples,
            cycle_compute_us: Percentiles::from_ns(&self.compute),
            wakeup_lateness_us: Percentiles::from_ns(&self.lateness),
            state_to_command_us: (!self.state_to_command.is_empty())
                .then(|| Percentiles::from_ns(&self.state_to_command)),
            libfranka_allocations_per_cycle: None,
            ipc: None,
        }
    }
}

/// A thread draining the sample ring into a [`LatencyFolder`].
pub struct FolderThread {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<(LatencyFolder, u64)>,
}

impl FolderThread {
    /// Starts draining `source` every few milliseconds.
    pub fn spawn(source: SampleSource) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("latency-fold".into())
            .spawn(move || {
                let mut folder = LatencyFolder::default();
                loop {
                    let stopping = flag.load(Ordering::Acquire);
                    while let Some(s) = source.pop() {
                        folder.add(&s);
                    }
                    if stopping {
                        return (folder, source.dropped());
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            })
            .expect("spawn the latency folder thread");
        Self { stop, handle }
    }

    /// Drains what is left and returns the folder and the dropped-sample count.
    pub fn finish(self) -> (LatencyFolder, u64) {
        self.stop.store(true, Ordering::Release);
        self.handle.join().expect("latency folder thread panicked")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overruns_and_lost_cycles_are_counted() {
        let mut f = LatencyFolder::default();
        for i in 0..1000u64 {
            f.add(&CycleSample {
                start_ns: i * PERIOD_NS,
                wakeup_lateness_ns: 10_000,
                compute_ns: 5_000,
                elapsed_cycles: 1,
            });
        }
        f.add(&CycleSample {
            start_ns: 1002 * PERIOD_NS,
            wakeup_lateness_ns: 990_000,
            compute_ns: 20_000,
            elapsed_cycles: 3,
        });
        let r = f.report("mock", 0);
        assert_eq!((r.cycles, r.overruns, r.lost_cycles), (1001, 1, 2));
        assert!((r.cycle_compute_us.p50 - 5.0).abs() < 0.01);
        assert!((r.wakeup_lateness_us.max - 990.0).abs() < 1.0);
        assert!(r.state_to_command_us.is_none());
        assert_eq!(f.series().len(), 101);
    }
}
