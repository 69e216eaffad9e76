//! The one clock both processes stamp messages with.

/// Nanoseconds on `CLOCK_MONOTONIC` (comparable across processes on one host).
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Nanoseconds on `CLOCK_REALTIME` (the system clock cameras stamp "global" and "system"
/// time in; NTP may slew or step it).
pub fn realtime_ns() -> i128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: as in `now_ns`; CLOCK_REALTIME always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    i128::from(ts.tv_sec) * 1_000_000_000 + i128::from(ts.tv_nsec)
}

/// A `CLOCK_REALTIME` reading and the `CLOCK_MONOTONIC` moment it was taken at: of
/// five readings each bracketed by two monotonic ones, the tightest (a preemption
/// between the reads widens a bracket); `(monotonic ns, realtime ns, half the bracket ns)`.
pub fn paired_reading() -> (u64, i128, u64) {
    let (mut best, mut pair) = (u64::MAX, (0, 0));
    for _ in 0..READINGS {
        let before = now_ns();
        let real = realtime_ns();
        let after = now_ns();
        if after - before < best {
            best = after - before;
            pair = (before + (after - before) / 2, real);
        }
    }
    (pair.0, pair.1, best / 2)
}

/// How often the system clock's offset from `CLOCK_MONOTONIC` is measured again.
const REMEASURE_NS: u64 = 1_000_000_000;
/// Readings per measurement; the tightest bracket wins.
const READINGS: usize = 5;

/// Maps system-clock (`CLOCK_REALTIME`) stamps onto `CLOCK_MONOTONIC`, the controller's clock:
/// the offset between the two is measured (a realtime reading bracketed by two monotonic
/// ones, the tightest of several), again every second, and its drift between measurements is
/// kept (NTP slewing the system clock shows up there), never assumed zero.
#[derive(Debug, Clone, Default)]
pub struct SystemToMonotonic {
    /// `CLOCK_MONOTONIC − CLOCK_REALTIME` (ns) and the monotonic time it was measured at.
    last: Option<(i128, u64)>,
    /// Drift of the offset between the last two measurements (ns per s).
    drift_ns_per_s: f64,
    /// Half the tightest bracket of the last measurement (ns): the offset's uncertainty.
    uncertainty_ns: u64,
}

impl SystemToMonotonic {
    /// Measures the offset now.
    pub fn new() -> Self {
        let mut map = Self::default();
        map.measure();
        map
    }

    fn measure(&mut self) {
        let (at, real, uncertainty) = paired_reading();
        let offset = i128::from(at) - real;
        if let Some((previous, previous_at)) = self.last {
            let dt_s = (at - previous_at) as f64 / 1e9;
            if dt_s > 0.0 {
                self.drift_ns_per_s = (offset - previous) as f64 / dt_s;
            }
        }
        self.last = Some((offset, at));
        self.uncertainty_ns = uncertainty;
    }

    /// The monotonic time of a system-clock stamp (ns), the offset measured again first if
    /// the last measurement is over a second old.
    pub fn to_monotonic(&mut self, realtime_ns: i128) -> u64 {
        if self
            .last
            .is_none_or(|(_, at)| now_ns().saturating_sub(at) > REMEASURE_NS)
        {
            self.measure();
        }
        let (offset, _) = self.last.expect("measured above");
        (realtime_ns + offset).max(0) as u64
    }

    /// The measured offset `CLOCK_MONOTONIC − CLOCK_REALTIME` (ns), its uncertainty (ns) and
    /// its drift between the last two measurements (ns per second).
    pub fn offset(&self) -> Option<(i128, u64, f64)> {
        self.last
            .map(|(offset, _)| (offset, self.uncertainty_ns, self.drift_ns_per_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_system_clock_stamp_maps_onto_the_monotonic_clock_it_was_taken_beside() {
        let mut map = SystemToMonotonic::new();
        let (_, uncertainty, _) = map.offset().expect("measured");
        for _ in 0..100 {
            let before = now_ns();
            let stamp = realtime_ns();
            let after = now_ns();
            let mapped = map.to_monotonic(stamp);
            // The mapped time lies in the bracket the stamp was read in, give or take the
            // offset's own uncertainty (and 1 ms for a system clock stepped meanwhile).
            let slack = uncertainty + 1_000_000;
            assert!(
                mapped + slack >= before && mapped <= after + slack,
                "{mapped} outside [{before}, {after}] ± {slack}"
            );
        }
    }
}
