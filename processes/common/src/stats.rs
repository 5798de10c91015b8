//! Fixed-size latency histogram: records on the hot path without
//! allocating, reports percentiles.
//!
//! Buckets are log-linear: 1 µs resolution below 1 ms, then 64 linear
//! sub-buckets per power of two, so a reported percentile is within 1.6 %
//! of the true value up to ~1 hour.

const LINEAR_US: usize = 1024;
const SUB: usize = 64;
const OCTAVES: usize = 22;
const BUCKETS: usize = LINEAR_US + OCTAVES * SUB;

/// Latencies in microseconds.
#[derive(Clone)]
pub struct LatencyHistogram {
    counts: Box<[u64; BUCKETS]>,
    n: u64,
    max_us: u64,
    sum_us: u128,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for LatencyHistogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LatencyHistogram").field("n", &self.n).field("p50_us", &self.percentile_us(50.0)).finish()
    }
}

fn bucket_of(us: u64) -> usize {
    if (us as usize) < LINEAR_US {
        return us as usize;
    }
    let octave = (63 - us.leading_zeros()) as usize; // ≥ 10
    let base = 1u64 << octave;
    let sub = ((us - base) * SUB as u64 / base) as usize;
    (LINEAR_US + (octave - 10) * SUB + sub).min(BUCKETS - 1)
}

fn bucket_upper_us(b: usize) -> u64 {
    if b < LINEAR_US {
        return b as u64;
    }
    let octave = (b - LINEAR_US) / SUB + 10;
    let sub = (b - LINEAR_US) % SUB;
    let base = 1u64 << octave;
    base + (sub as u64 + 1) * base / SUB as u64 - 1
}

impl LatencyHistogram {
    pub fn new() -> Self {
        Self { counts: Box::new([0; BUCKETS]), n: 0, max_us: 0, sum_us: 0 }
    }

    /// Records one latency in nanoseconds.
    pub fn record_ns(&mut self, ns: u64) {
        let us = ns / 1000;
        self.counts[bucket_of(us)] += 1;
        self.n += 1;
        self.max_us = self.max_us.max(us);
        self.sum_us += u128::from(us);
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn max_us(&self) -> u64 {
        self.max_us
    }

    pub fn mean_us(&self) -> f64 {
        if self.n == 0 { 0.0 } else { self.sum_us as f64 / self.n as f64 }
    }

    /// The `p`-th percentile (0..=100), microseconds; 0 when empty.
    pub fn percentile_us(&self, p: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((p / 100.0) * self.n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return bucket_upper_us(b).min(self.max_us);
            }
        }
        self.max_us
    }

    pub fn reset(&mut self) {
        self.counts.fill(0);
        self.n = 0;
        self.max_us = 0;
        self.sum_us = 0;
    }

    /// p50 / p99 / p99.9 / max / mean / count as JSON-ready pairs.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.n,
            p50_us: self.percentile_us(50.0),
            p99_us: self.percentile_us(99.0),
            p999_us: self.percentile_us(99.9),
            max_us: self.max_us,
            mean_us: self.mean_us(),
        }
    }
}

/// Percentiles of a [`LatencyHistogram`], as the stats files write them
/// (`p99_9_us`, the mean to 0.1 µs).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: u64,
    pub p99_us: u64,
    #[serde(rename = "p99_9_us")]
    pub p999_us: u64,
    pub max_us: u64,
    #[serde(serialize_with = "tenths")]
    pub mean_us: f64,
}

fn tenths<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64((v * 10.0).round() / 10.0)
}

/// Counts the messages a stream lost between two received ones.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SeqGaps {
    last: Option<u64>,
    /// Messages missing between consecutive received sequence numbers.
    pub lost: u64,
    /// The sequence went back (the producer restarted and counts from 0 again).
    pub restarts: u64,
}

impl SeqGaps {
    pub fn see(&mut self, seq: u64) {
        match self.last {
            Some(l) if seq > l => self.lost += seq - l - 1,
            Some(_) => self.restarts += 1,
            None => {}
        }
        self.last = Some(seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut h = LatencyHistogram::new();
        // 1..=1000 µs, once each: p50 = 500, p99 = 990, max = 1000.
        for us in 1..=1000u64 {
            h.record_ns(us * 1000);
        }
        assert_eq!(h.count(), 1000);
        assert_eq!(h.percentile_us(50.0), 500);
        assert_eq!(h.percentile_us(99.0), 990);
        assert_eq!(h.max_us(), 1000);
        assert!((h.mean_us() - 500.5).abs() < 1e-9);
    }

    #[test]
    fn large_values_are_within_two_percent() {
        let mut h = LatencyHistogram::new();
        for _ in 0..100 {
            h.record_ns(12_345_000); // 12.345 ms
        }
        let p = h.percentile_us(50.0) as f64;
        assert!((p - 12_345.0).abs() / 12_345.0 < 0.02, "{p}");
    }

    #[test]
    fn a_summary_writes_the_stats_files_field_names() {
        let mut h = LatencyHistogram::new();
        for us in [100, 200, 301] {
            h.record_ns(us * 1000);
        }
        let v = serde_json::to_value(h.summary()).unwrap();
        assert_eq!(v["count"], 3);
        assert_eq!(v["p99_9_us"], 301);
        assert!(v.get("p999_us").is_none());
        // 601 / 3 = 200.333… µs, written to 0.1 µs.
        assert_eq!(v["mean_us"], 200.3);
    }

    #[test]
    fn empty_histogram_reports_zero() {
        let h = LatencyHistogram::new();
        assert_eq!(h.percentile_us(99.0), 0);
        assert_eq!(h.summary().count, 0);
    }

    #[test]
    fn buckets_are_monotonic() {
        let mut last = 0;
        for us in [0u64, 1, 1023, 1024, 1025, 2047, 2048, 1 << 20, 1 << 31] {
            let b = bucket_of(us);
            assert!(b >= last);
            assert!(bucket_upper_us(b) >= us, "{us}");
            last = b;
        }
    }

    #[test]
    fn gaps_count_lost_messages_and_restarts_separately() {
        let mut g = SeqGaps::default();
        for s in [5, 6, 9, 10, 0, 1, 3] {
            g.see(s);
        }
        assert_eq!(g.lost, 2 + 1, "7, 8 and 2 are missing");
        assert_eq!(g.restarts, 1);
    }
}
