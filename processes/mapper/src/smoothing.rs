//! Median + Gaussian smoothing and hole filling (system.md §8, Eq. 12).
//!
//! The map keeps, per cell, the median of the known raw heights in its
//! (2r+1)² window (r = `median_radius_cells`) and the Gaussian sums of
//! Eq. 12 over its (2R+1)² window:
//! N = Σ w·median, D = Σ w over cells whose median is known, K = their count,
//! with w(i, j) = e^(−k(i²+j²)). The smoothed height is N / D: normalised by
//! the weights of the cells that actually have a value, as Eq. 12 asks. A
//! cell without a raw height of its own is filled (interpolated) when
//! K ≥ `min_known_for_fill`, which closes scanning gaps (system.md §6.5).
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
