//! Median + Gaussian smoothing and hole filling (docs/system.md §8, Eq. 12).
//!
//! The map keeps, per cell, the median of the known raw heights in its
//! (2r+1)² window (r = `median_radius_cells`) and the Gaussian sums of
//! Eq. 12 over its (2R+1)² window:
//! N = Σ w·median, D = Σ w over cells whose median is known, K = their count,
//! with w(i, j) = e^(−k(i²+j²)). The smoothed height is N / D: normalised by
//! the weights of the cells that actually have a value, as Eq. 12 asks. A
//! cell without a raw height of its own is filled (interpolated) when
//! K ≥ `min_known_for_fill`, which closes scanning gaps (docs/system.md §6.5).
//!
//! The sums are updated incrementally: a median that changes by Δ adds w·Δ
//! to the N of the (2R+1)² cells around it (and w to D, 1 to K when it became
//! known), so a scan costs O(changed cells · (2R+1)²), independent of the
//! map's size. Medians only ever change from unknown to known or between
//! known values (a cell never forgets its height), so D and K only grow and
//! the known/unknown decision never depends on rounding.

use tilt3d_config::SmoothingConfig;

/// Largest window side the configuration allows (median radius ≤ 4,
/// Gaussian radius ≤ 8, see `SmoothingConfig::validate`).
pub const MAX_MEDIAN_WINDOW: usize = 9 * 9;

/// The Eq. 12 weights of a (2R+1)² window, row-major from (−R, −R).
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianKernel {
    pub radius: i32,
    pub weights: Vec<f64>,
}

impl GaussianKernel {
    pub fn new(cfg: &SmoothingConfig) -> Self {
        let r = cfg.radius_cells as i32;
        let mut weights = Vec::with_capacity(((2 * r + 1) * (2 * r + 1)) as usize);
        for i in -r..=r {
            for j in -r..=r {
                weights.push((-cfg.k * f64::from(i * i + j * j)).exp());
            }
        }
        Self { radius: r, weights }
    }

    pub fn side(&self) -> i32 {
        2 * self.radius + 1
    }

    /// w(i, j) for |i|, |j| ≤ R.
    pub fn weight(&self, i: i32, j: i32) -> f64 {
        self.weights[((i + self.radius) * self.side() + (j + self.radius)) as usize]
    }
}

/// Median of `v` (sorted in place); the mean of the two middle values for an
/// even count. `None` for an empty slice.
pub fn median_in_place(v: &mut [f32]) -> Option<f32> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    // Insertion sort: n ≤ 81 and usually ≤ 9; no allocation, NaN-free input.
    for i in 1..n {
        let x = v[i];
        let mut k = i;
        while k > 0 && v[k - 1] > x {
            v[k] = v[k - 1];
            k -= 1;
        }
        v[k] = x;
    }
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

/// Windows up to this many values take [`median_of`]'s branch-free path
/// (median radius ≤ 1, the default 3 × 3).
const NETWORK_MEDIAN_MAX: usize = 9;

/// (min, max) of two non-NaN values as plain compare-selects (`minss` /
/// `maxss`), no NaN handling.
#[inline(always)]
fn sort2(a: f32, b: f32) -> (f32, f32) {
    (if a < b { a } else { b }, if a < b { b } else { a })
}

#[inline(always)]
fn sort3(a: f32, b: f32, c: f32) -> (f32, f32, f32) {
    let (a, b) = sort2(a, b);
    let (b, c) = sort2(b, c);
    let (a, b) = sort2(a, b);
    (a, b, c)
}

/// [`median_in_place`] without its data-dependent branches for windows of
/// up to 9 values: bit for bit the same value. Non-NaN floats that compare
/// equal have equal bits except −0 and +0, whose order a sorting network
/// may swap where the stable insertion sort would not, so a window holding
/// a zero is sorted instead; otherwise any exact selection gives the same
/// bits. A full 3 × 3 window: with its rows sorted and then its columns,
/// the median is the median of the anti-diagonal, i.e. of the largest row
/// minimum, the median of the row medians and the smallest row maximum.
/// Fewer values: padded with +∞ and sorted by an odd-even transposition
/// network (9 rounds sort 9 values). Both are comparator networks, checked
/// on all 2⁹ inputs of 0s and 1s, which suffices (the 0-1 principle).
/// Larger windows are sorted. `v` may be reordered.
pub fn median_of(v: &mut [f32]) -> Option<f32> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    if n > NETWORK_MEDIAN_MAX || v.contains(&0.0) {
        return median_in_place(v);
    }
    if n == 9 {
        let r0 = sort3(v[0], v[1], v[2]);
        let r1 = sort3(v[3], v[4], v[5]);
        let r2 = sort3(v[6], v[7], v[8]);
        let lo = sort3(r0.0, r1.0, r2.0).2;
        let mid = sort3(r0.1, r1.1, r2.1).1;
        let hi = sort3(r0.2, r1.2, r2.2).0;
        return Some(sort3(lo, mid, hi).1);
    }
    let mut w = [f32::INFINITY; NETWORK_MEDIAN_MAX];
    w[..n].copy_from_slice(v);
    for round in 0..NETWORK_MEDIAN_MAX {
        let mut i = round % 2;
        while i + 1 < NETWORK_MEDIAN_MAX {
            (w[i], w[i + 1]) = sort2(w[i], w[i + 1]);
            i += 2;
        }
    }
    Some(if n % 2 == 1 { w[n / 2] } else { 0.5 * (w[n / 2 - 1] + w[n / 2]) })
}

/// Eq. 12 evaluated directly (no incremental sums) on a dense window of
/// medians (`NaN` = unknown) centred at (`ci`, `cj`): the reference the grid's
/// incremental sums are tested against. Returns (N/D, K).
pub fn gaussian_direct(
    kernel: &GaussianKernel,
    medians: &[f32],
    cols: usize,
    ci: usize,
    cj: usize,
) -> (Option<f64>, u32) {
    let (mut num, mut den, mut known) = (0.0, 0.0, 0);
    let r = kernel.radius;
    for i in -r..=r {
        for j in -r..=r {
            let (a, b) = (ci as i32 + i, cj as i32 + j);
            if a < 0 || b < 0 || b as usize >= cols {
                continue;
            }
            let Some(&v) = medians.get(a as usize * cols + b as usize) else { continue };
            if v.is_nan() {
                continue;
            }
            let w = kernel.weight(i, j);
            num += w * f64::from(v);
            den += w;
            known += 1;
        }
    }
    ((den > 0.0).then(|| num / den), known)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_is_eq12() {
        let k = GaussianKernel::new(&SmoothingConfig { radius_cells: 2, k: 0.5, ..SmoothingConfig::default() });
        assert_eq!(k.weights.len(), 25);
        assert_eq!(k.weight(0, 0), 1.0);
        assert!((k.weight(1, 2) - (-2.5f64).exp()).abs() < 1e-15);
        assert_eq!(k.weight(-2, 1), k.weight(2, -1));
    }

    #[test]
    fn median_odd_even_and_outlier() {
        assert_eq!(median_in_place(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median_in_place(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median_in_place(&mut []), None);
        let mut w = [0.0, 0.01, -0.01, 0.0, 0.5, 0.0, 0.01, 0.0, -0.01];
        assert_eq!(median_in_place(&mut w), Some(0.0), "a single spike does not survive the median");
    }

    #[test]
    fn rank_median_equals_the_sorted_median_bit_for_bit() {
        let mut s = 0x9e37_79b9u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        // Few distinct values (ties), signed zeros, and spread values.
        let pool = [0.0f32, -0.0, 0.01, -0.01, 0.02, 1e-7, -1e-7, 0.5];
        for round in 0..200_000 {
            // Every other window a full 3 × 3 one, the default's usual case.
            let n = if round % 4 < 2 { 9 } else { 1 + (next() % 20) as usize };
            let mut v = [0f32; 20];
            for x in &mut v[..n] {
                let r = next();
                *x = if round % 2 == 0 { pool[(r % 8) as usize] } else { (r % 20_001) as f32 / 1e4 - 1.0 };
            }
            let mut a = v;
            let mut b = v;
            let want = median_in_place(&mut a[..n]).unwrap();
            let got = median_of(&mut b[..n]).unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "{:?}", &v[..n]);
        }
        assert_eq!(median_of(&mut []), None);
    }

    #[test]
    fn gaussian_normalises_by_known_weights() {
        // Two known cells with a one-cell gap between them: the gap is filled
        // with their weighted mean, equal weights → the midpoint.
        let k = GaussianKernel::new(&SmoothingConfig::default());
        let row = [f32::NAN, 0.10, f32::NAN, 0.20, f32::NAN];
        let (v, known) = gaussian_direct(&k, &row, 5, 0, 2);
        assert_eq!(known, 2);
        assert!((v.unwrap() - 0.15).abs() < 1e-7);
    }
}
