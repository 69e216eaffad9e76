//! Exposure times of a recording played back: its stamps (seconds from its first frame) moved
//! onto the session's clock so that its first frame is exposed when it is first asked for,
//! and every later one as long after as it was recorded.

/// Maps a recording's stamps onto the session clock, anchored at the first frame taken.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReplayedTime {
    /// The first frame's recorded stamp (s) and its session time (ns).
    anchor: Option<(f64, u64)>,
}

impl ReplayedTime {
    /// The session time of a frame recorded at `stamp_s`, `now_ns` being the session time
    /// of the request (it anchors the mapping on the first call).
    pub fn exposure_ns(&mut self, stamp_s: f64, now_ns: u64) -> u64 {
        let (first_s, first_ns) = *self.anchor.get_or_insert((stamp_s, now_ns));
        let offset_ns = ((stamp_s - first_s) * 1e9).round();
        (first_ns as f64 + offset_ns).max(0.0) as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_keep_their_recorded_spacing_from_the_first_one_asked_for() {
        let mut time = ReplayedTime::default();
        assert_eq!(time.exposure_ns(2.5, 7_000_000_000), 7_000_000_000);
        assert_eq!(
            time.exposure_ns(2.5 + 1.0 / 30.0, 9_000_000_000),
            7_033_333_333
        );
        assert_eq!(time.exposure_ns(4.0, 0), 8_500_000_000);
    }
}
