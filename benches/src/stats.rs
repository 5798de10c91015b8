//! Exact percentiles of nanosecond samples, and the JSON form of the
//! project's [`LatencyHistogram`] summaries.
//!
//! The transport bench keeps raw samples: same-core round trips are a few
//! microseconds, below the 1 µs resolution of `tilt3d_common::stats`
//! histograms, and the sample count is bounded (`--max-round-trips`), so the
//! buffer is allocated once before measuring. The group latency bench records
//! into the project's histogram like the processes themselves do.

use serde::Serialize;
use tilt3d_common::stats::LatencySummary;

/// Nearest-rank percentile `p` (0 < p ≤ 100) of `sorted` (ascending); 0 when empty.
pub fn percentile_sorted(sorted: &[u64], p: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    // The epsilon keeps 0.999 × 1000 = 999.000…1 at rank 999, not 1000.
    let rank = ((p / 100.0) * sorted.len() as f64 - 1e-9).ceil().max(1.0) as usize;
    sorted[rank.min(sorted.len()) - 1]
}

/// Percentiles of one measured quantity, microseconds with 0.01 µs resolution.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Summary {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    #[serde(rename = "p99_9_us")]
    pub p999_us: f64,
    pub max_us: f64,
    pub mean_us: f64,
}

fn us(ns: u64) -> f64 {
    (ns as f64 / 10.0).round() / 100.0
}

impl Summary {
    /// Sorts `samples_ns` in place and summarises them.
    pub fn from_samples(samples_ns: &mut [u64]) -> Self {
        if samples_ns.is_empty() {
            return Self::default();
        }
        samples_ns.sort_unstable();
        let sum: u128 = samples_ns.iter().map(|&s| u128::from(s)).sum();
        Self {
            count: samples_ns.len() as u64,
            p50_us: us(percentile_sorted(samples_ns, 50.0)),
            p99_us: us(percentile_sorted(samples_ns, 99.0)),
            p999_us: us(percentile_sorted(samples_ns, 99.9)),
            max_us: us(*samples_ns.last().unwrap_or(&0)),
            mean_us: ((sum as f64 / samples_ns.len() as f64) / 10.0).round() / 100.0,
        }
    }
}

/// `a / b` to three significant digits (a 25× difference stays 0.0400, not
/// 0.04 or 0.00); `None` when `b` is zero (no samples).
pub fn ratio(a: f64, b: f64) -> Option<f64> {
    if b.is_nan() || b <= 0.0 {
        return None;
    }
    let r = a / b;
    if r == 0.0 || !r.is_finite() {
        return Some(r);
    }
    let scale = 10f64.powi(2 - r.abs().log10().floor() as i32);
    Some((r * scale).round() / scale)
}

/// A [`LatencySummary`] (whole microseconds) as JSON.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StageSummary {
    pub count: u64,
    pub p50_us: u64,
    pub p99_us: u64,
    #[serde(rename = "p99_9_us")]
    pub p999_us: u64,
    pub max_us: u64,
    pub mean_us: f64,
}

impl From<LatencySummary> for StageSummary {
    fn from(s: LatencySummary) -> Self {
        Self {
            count: s.count,
            p50_us: s.p50_us,
            p99_us: s.p99_us,
            p999_us: s.p999_us,
            max_us: s.max_us,
            mean_us: (s.mean_us * 10.0).round() / 10.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v: Vec<u64> = (1..=1000).collect();
        assert_eq!(percentile_sorted(&v, 50.0), 500);
        assert_eq!(percentile_sorted(&v, 99.0), 990);
        assert_eq!(percentile_sorted(&v, 99.9), 999);
        assert_eq!(percentile_sorted(&v, 100.0), 1000);
        // p → 0 gives the minimum, never an index underflow
        assert_eq!(percentile_sorted(&v, 0.0), 1);
        assert_eq!(percentile_sorted(&[], 50.0), 0);
        // one sample is every percentile
        assert_eq!(percentile_sorted(&[7], 99.9), 7);
    }

    #[test]
    fn summary_sorts_and_converts_to_microseconds() {
        // 10 samples, unsorted: 1.0 .. 10.0 µs, one outlier 1 ms
        let mut v: Vec<u64> = vec![5000, 1000, 3000, 2000, 4000, 6000, 7000, 8000, 9000, 1_000_000];
        let s = Summary::from_samples(&mut v);
        assert_eq!(s.count, 10);
        assert_eq!(s.p50_us, 5.0);
        assert_eq!(s.p99_us, 1000.0);
        assert_eq!(s.max_us, 1000.0);
        assert_eq!(s.mean_us, 104.5);
        assert_eq!(Summary::from_samples(&mut []), Summary::default());
        // sub-microsecond resolution survives (the reason for raw samples)
        let s = Summary::from_samples(&mut [5_432, 5_437]);
        assert_eq!(s.p50_us, 5.43);
        assert_eq!(s.max_us, 5.44);
    }

    #[test]
    fn ratio_rounds_and_refuses_division_by_zero() {
        assert_eq!(ratio(9.05, 5.70), Some(1.59));
        assert_eq!(ratio(18.13, 4838.74), Some(0.00375));
        assert_eq!(ratio(4838.74, 18.13), Some(267.0));
        assert_eq!(ratio(0.0, 3.0), Some(0.0));
        assert_eq!(ratio(1.0, 0.0), None);
    }

    #[test]
    fn summary_json_field_names() {
        let s = Summary { count: 3, p50_us: 1.5, p99_us: 2.0, p999_us: 2.5, max_us: 3.0, mean_us: 1.75 };
        let j = serde_json::to_value(s).unwrap();
        assert_eq!(j["p99_9_us"], 2.5);
        assert_eq!(j["count"], 3);
        let mut h = tilt3d_common::stats::LatencyHistogram::new();
        for us in [10u64, 20, 30] {
            h.record_ns(us * 1000);
        }
        let j = serde_json::to_value(StageSummary::from(h.summary())).unwrap();
        assert_eq!(j["p50_us"], 20);
        assert_eq!(j["max_us"], 30);
        assert_eq!(j["p99_9_us"], 30);
    }
}
