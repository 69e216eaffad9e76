//! Latency profiling: the real-time cycle pushes one [`CycleSample`] per cycle into a
//! preallocated wait-free ring; a normal thread folds them into HDR histograms and a time
//! series, and writes the report (`latency.json` + `latency.png`).

pub mod fold;
pub mod plot;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;

pub use fold::{LatencyFolder, LatencyReport, Percentiles};

/// Timing of one control cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CycleSample {
    /// Time the cycle started (ns, monotonic).
    pub start_ns: u64,
    /// How late the cycle woke after its deadline (ns; mock timer only, else 0).
    pub wakeup_lateness_ns: u64,
    /// Time spent in the controller's cycle (ns).
    pub compute_ns: u64,
    /// Control periods since the previous cycle (1 normally).
    pub elapsed_cycles: u32,
}

/// The real-time side of the sample ring: `record` never blocks and never allocates.
pub struct CycleRecorder {
    ring: Arc<ArrayQueue<CycleSample>>,
    dropped: Arc<AtomicU64>,
    last_cycle_ns: Arc<AtomicU64>,
}

impl CycleRecorder {
    /// Records one cycle; when the folder falls behind the sample is counted as dropped.
    pub fn record(&mut self, sample: CycleSample) {
        self.last_cycle_ns.store(sample.start_ns, Ordering::Relaxed);
        if self.ring.push(sample).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Marks the loop alive at `now_ns` (monotonic) without a sample: its thread is set up and
    /// its first cycle is due.
    pub fn mark_alive(&self, now_ns: u64) {
        self.last_cycle_ns.store(now_ns, Ordering::Relaxed);
    }

    /// The start time (ns, monotonic) of the last recorded cycle, readable from any thread:
    /// a supervisor sees from it when the loop has stopped cycling.
    pub fn heartbeat(&self) -> Arc<AtomicU64> {
        self.last_cycle_ns.clone()
    }
}

/// The reading side of the ring.
pub struct SampleSource {
    ring: Arc<ArrayQueue<CycleSample>>,
    dropped: Arc<AtomicU64>,
}

impl SampleSource {
    /// Takes the oldest sample, if any.
    pub fn pop(&self) -> Option<CycleSample> {
        self.ring.pop()
    }

    /// Samples lost because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

/// A ring of `capacity` samples, split into its writer and its reader.
pub fn sample_ring(capacity: usize) -> (CycleRecorder, SampleSource) {
    let ring = Arc::new(ArrayQueue::new(capacity));
    let dropped = Arc::new(AtomicU64::new(0));
    (
        CycleRecorder {
            ring: ring.clone(),
            dropped: dropped.clone(),
            last_cycle_ns: Arc::new(AtomicU64::new(0)),
        },
        SampleSource { ring, dropped },
    )
}
