//! The edge-aware beam filter: beyond the DAF (docs/system.md §7).
//!
//! The DAF (Eq. 9–11) compares a range with its four cross neighbours. On
//! the LMS291's noise (σ_static 1 cm on cm words) it cannot reject 98 % of
//! mixed pixels while keeping 98 % of clean beams (README, experiment 1):
//! a clean range on a grazing floor differs from its neighbours by as much
//! as a mixed pixel does, and while the table moves δ grows with speed
//! (Eq. 11) and lets mixed pixels through.
//!
//! What a mixed pixel is, geometrically: a return from the footprint that
//! straddles a depth edge, so its range lies *between* the two surfaces and
//! on *neither*. Both are tested within one scan, against straight-line
//! fits of the range along the scan through the beams on each side
//! ([`EdgeFilterConfig::fit_beams`], no-echo beams skipped), each of which
//! predicts this beam's range from one surface:
//! - **mixed**: the two adjacent beams differ by more than
//!   `jump_sigmas`·σ (there is an edge here), the range misses both
//!   predictions by more than the allowance a = `allowance_sigmas`·√(σ² +
//!   (slope·jitter)²) (the slope term: a steep surface seen by a beam whose
//!   direction jitters by `beam_jitter_deg` moves along its own fit), and it
//!   lies between the two predictions;
//! - **pulse**: the range misses both predictions by more than
//!   `pulse_factor`·a + `pulse_margin_cm`: a return on no surface around it
//!   (pulse noise, docs/system.md §6.2);
//! - **isolated**: a return with no ranged neighbour in its scan (what
//!   pulse noise among no-echo beams looks like), or, while robot and table
//!   stand still, one that no cross neighbour (Eq. 10) confirms within
//!   `still_delta_cm`: with nothing moving, a clean surface is re-measured
//!   every scan; with `outlier_factor` > 0 also, moving or not, a range off
//!   both fits by more than that many allowances that no cross neighbour
//!   confirms within Eq. 11's δ (the DAF's test, asked only of outliers; a
//!   beam with one fit only is left to the pulse test: asking it too cost
//!   0.6 % of the obstacle course's clean beams for no fewer false cells).
//!
//! The one-scan delay of the DAF is kept (the still test needs scan i+1);
//! the fits cost O(1) per beam from prefix sums computed once per scan,
//! into buffers allocated when the filter is made.

use tilt3d_config::EdgeFilterConfig;

use crate::daf::{min_neighbour_difference_cm, sigma_static_cm};

/// Why the filter rejected a beam (`ScanReport::reject_reasons`).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// Not rejected.
    None = 0,
    /// The DAF's Eq. 11 test (`filter = "daf"`).
    Daf = 1,
    /// Between two surfaces and on neither: a mixed pixel.
    Mixed = 2,
    /// On no surface around it: pulse noise.
    Pulse = 3,
    /// Confirmed by no neighbour.
    Isolated = 4,
}

impl RejectReason {
    /// The name used in logs, the beam log and the Foxglove points.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::None => "none",
            RejectReason::Daf => "daf",
            RejectReason::Mixed => "mixed",
            RejectReason::Pulse => "pulse",
            RejectReason::Isolated => "isolated",
        }
    }
}

/// A straight-line fit of range against beam index: the prediction at the
/// beam being judged and the slope (cm per beam).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    at_cm: f64,
    slope_cm_per_beam: f64,
}

/// A least-squares line through some beams, evaluated at beam `j`, before
/// its one division: the prediction is `at_num / den`, the slope
/// `slope_num / den` (den > 0). Whether a range misses the prediction by more
/// than a bound needs no division (|ρ·den − at_num| > bound·den), and most
/// beams are judged by that alone.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Line {
    at_num: f64,
    slope_num: f64,
    den: f64,
}

impl Line {
    /// |ρ − prediction| > `bound_cm`.
    fn misses(&self, rho_cm: f64, bound_cm: f64) -> bool {
        (rho_cm * self.den - self.at_num).abs() > bound_cm * self.den
    }

    fn fit(&self) -> Fit {
        let inv = 1.0 / self.den;
        Fit { at_cm: self.at_num * inv, slope_cm_per_beam: self.slope_num * inv }
    }
}

/// Running sums over the ranged beams of a scan: count, Σj, Σj², Σρ, Σjρ.
type Sums = [f64; 5];

/// The filter with its per-scan buffers.
#[derive(Debug, Clone)]
pub struct EdgeAwareFilter {
    cfg: EdgeFilterConfig,
    /// `prefix[k]` = sums over beams `0..k` (no-echo beams add nothing).
    prefix: Box<[Sums]>,
    /// Beam jitter in beam indices for the current layout.
    jitter_beams: f64,
}

impl EdgeAwareFilter {
    pub fn new(cfg: &EdgeFilterConfig, max_beams: usize) -> Self {
        Self { cfg: *cfg, prefix: vec![[0.0; 5]; max_beams + 1].into_boxed_slice(), jitter_beams: 0.0 }
    }

    /// Prepares the fits for scan `cm` (ranges in cm, NaN = no echo) whose
    /// beams are `resolution_deg` apart.
    pub fn prepare(&mut self, cm: &[f32], resolution_deg: f64) {
        self.jitter_beams = if resolution_deg > 0.0 { self.cfg.beam_jitter_deg / resolution_deg } else { 0.0 };
        let mut s: Sums = [0.0; 5];
        self.prefix[0] = s;
        for (k, &r) in cm.iter().enumerate() {
            if !r.is_nan() {
                let (x, y) = (k as f64, f64::from(r));
                s[0] += 1.0;
                s[1] += x;
                s[2] += x * x;
                s[3] += y;
                s[4] += x * y;
            }
            self.prefix[k + 1] = s;
        }
    }

    /// The line through the ranged beams of `lo..hi`, evaluated at beam `j`;
    /// `None` with fewer than 3 ranged beams there.
    fn line(&self, lo: usize, hi: usize, j: usize) -> Option<Line> {
        let (a, b) = (&self.prefix[lo], &self.prefix[hi]);
        let n = b[0] - a[0];
        if n < 3.0 {
            return None;
        }
        let (sx, sxx, sy, sxy) = (b[1] - a[1], b[2] - a[2], b[3] - a[3], b[4] - a[4]);
        let den = n * sxx - sx * sx;
        if den <= 0.0 {
            return None;
        }
        // slope = (nΣjρ − ΣjΣρ)/D, intercept = (ΣρΣj² − ΣjΣjρ)/D.
        let slope_num = n * sxy - sx * sy;
        Some(Line { at_num: sy * sxx - sx * sxy + j as f64 * slope_num, slope_num, den })
    }

    /// Judges beam `j` of the prepared scan `cur`. `prev`/`next` are the
    /// neighbouring scans (Eq. 10) when they are neighbours; `still` when
    /// robot and table stand still.
    /// `delta_cm` is Eq. 11's δ for this beam.
    pub fn judge(
        &self,
        prev: Option<&[f32]>,
        cur: &[f32],
        next: Option<&[f32]>,
        j: usize,
        still: bool,
        delta_cm: f64,
    ) -> RejectReason {
        let rho = cur[j];
        debug_assert!(!rho.is_nan(), "no-echo beams are decided before the filter");
        let n = cur.len();
        let left_nb = if j > 0 { cur[j - 1] } else { f32::NAN };
        let right_nb = cur.get(j + 1).copied().unwrap_or(f32::NAN);
        if left_nb.is_nan() && right_nb.is_nan() {
            // A return with no ranged neighbour in its scan; across scans
            // only a still scene confirms anything.
            let confirmed = still && confirmed_across(prev, next, j, rho, self.cfg.still_delta_cm);
            return if confirmed { RejectReason::None } else { RejectReason::Isolated };
        }
        let rho = f64::from(rho);
        let sigma = sigma_static_cm(rho);
        let w = self.cfg.fit_beams;
        let left = self.line(j.saturating_sub(w), j, j);
        // Every test below needs the range off a fit by more than its
        // allowance, which is at least `allowance_sigmas`·σ (pulse_factor ≥ 1
        // and the margin ≥ 0 by validation): most beams stop at that bound
        // on the left fit, before the right one and the square roots.
        let least = self.cfg.allowance_sigmas * sigma;
        let on_left_surface = left.is_some_and(|l| !l.misses(rho, least));
        let right = if on_left_surface { None } else { self.line(j + 1, (j + 1 + w).min(n), j) };
        let allowance = |f: &Fit| {
            let along = f.slope_cm_per_beam * self.jitter_beams;
            self.cfg.allowance_sigmas * (sigma * sigma + along * along).sqrt()
        };
        if on_left_surface {
            // Neither mixed nor pulse noise.
        } else if let (Some(l), Some(r)) = (left, right) {
            if l.misses(rho, least) && r.misses(rho, least) {
                let (l, r) = (l.fit(), r.fit());
                let (el, er) = ((rho - l.at_cm).abs(), (rho - r.at_cm).abs());
                let (al, ar) = (allowance(&l), allowance(&r));
                let edge = !left_nb.is_nan()
                    && !right_nb.is_nan()
                    && f64::from((left_nb - right_nb).abs()) > self.cfg.jump_sigmas * sigma;
                let between = rho > l.at_cm.min(r.at_cm) && rho < l.at_cm.max(r.at_cm);
                if edge && el > al && er > ar && between {
                    return RejectReason::Mixed;
                }
                // A thin object (a chair leg, a cable) is also on no surface
                // of its scan, but the scans before and after see it again at
                // this beam within Eq. 11's δ; pulse noise is not seen again.
                if el > self.cfg.pulse_factor * al + self.cfg.pulse_margin_cm
                    && er > self.cfg.pulse_factor * ar + self.cfg.pulse_margin_cm
                    && !confirmed_across(prev, next, j, rho as f32, delta_cm)
                {
                    return RejectReason::Pulse;
                }
                let k = self.cfg.outlier_factor;
                if k > 0.0 && el > k * al && er > k * ar && !confirmed_by_cross_neighbour(prev, cur, next, j, delta_cm)
                {
                    return RejectReason::Isolated;
                }
            }
        } else if let Some(line) = left.or(right) {
            // One surface only (the other side is no echo or the scan's end):
            // a return far off it, that the scans before and after do not
            // confirm within Eq. 11's δ, is pulse noise.
            if line.misses(rho, self.cfg.pulse_factor * least + self.cfg.pulse_margin_cm) {
                let f = line.fit();
                let e = (rho - f.at_cm).abs();
                if e > self.cfg.pulse_factor * allowance(&f) + self.cfg.pulse_margin_cm
                    && !confirmed_across(prev, next, j, rho as f32, delta_cm)
                {
                    return RejectReason::Pulse;
                }
            }
        }
        if still && !confirmed_by_cross_neighbour(prev, cur, next, j, self.cfg.still_delta_cm) {
            return RejectReason::Isolated;
        }
        RejectReason::None
    }
}

/// Whether one of beam `j`'s four cross neighbours (Eq. 10: the same beam in
/// the scans before and after, the adjacent beams of its scan) lies within
/// `delta_cm` of it.
fn confirmed_by_cross_neighbour(
    prev: Option<&[f32]>,
    cur: &[f32],
    next: Option<&[f32]>,
    j: usize,
    delta_cm: f64,
) -> bool {
    let (up, down) = same_beam(prev, next, j);
    let left = if j > 0 { cur[j - 1] } else { f32::NAN };
    let right = cur.get(j + 1).copied().unwrap_or(f32::NAN);
    min_neighbour_difference_cm(cur[j], [up, down, left, right]).is_some_and(|d| f64::from(d) <= delta_cm)
}

/// Whether beam `j` of the scan before or after lies within `delta_cm` of `rho`.
fn confirmed_across(prev: Option<&[f32]>, next: Option<&[f32]>, j: usize, rho: f32, delta_cm: f64) -> bool {
    let (up, down) = same_beam(prev, next, j);
    min_neighbour_difference_cm(rho, [up, down, f32::NAN, f32::NAN]).is_some_and(|d| f64::from(d) <= delta_cm)
}

/// Beam `j` of the scans before and after (Eq. 10's i±1), NaN where absent.
fn same_beam(prev: Option<&[f32]>, next: Option<&[f32]>, j: usize) -> (f32, f32) {
    let at = |s: Option<&[f32]>| s.and_then(|p| p.get(j).copied()).unwrap_or(f32::NAN);
    (at(prev), at(next))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter() -> EdgeAwareFilter {
        EdgeAwareFilter::new(&EdgeFilterConfig::default(), 64)
    }

    /// A floor at 300 cm, a step to 200 cm from beam 20 on.
    fn edge_scan() -> Vec<f32> {
        (0..40).map(|j| if j < 20 { 300.0 + 0.2 * j as f32 } else { 200.0 + 0.1 * j as f32 }).collect()
    }

    #[test]
    fn a_range_between_two_surfaces_at_an_edge_is_a_mixed_pixel() {
        let mut s = edge_scan();
        s[20] = 252.0; // half-way: the footprint straddled the edge
        let mut f = filter();
        f.prepare(&s, 0.5);
        assert_eq!(f.judge(None, &s, None, 20, false, 8.0), RejectReason::Mixed);
        // The surfaces' own beams on both sides of the edge are kept.
        for j in [17, 18, 19, 21, 22, 23] {
            assert_eq!(f.judge(None, &s, None, j, false, 8.0), RejectReason::None, "beam {j}");
        }
    }

    #[test]
    fn the_first_beam_on_the_near_surface_is_no_mixed_pixel() {
        let s = edge_scan();
        let mut f = filter();
        f.prepare(&s, 0.5);
        // Beam 20 lies on the right-hand fit: one surface explains it.
        assert_eq!(f.judge(None, &s, None, 20, false, 8.0), RejectReason::None);
        assert_eq!(f.judge(None, &s, None, 19, false, 8.0), RejectReason::None);
    }

    #[test]
    fn a_return_on_no_surface_is_pulse_noise_and_its_neighbours_stay() {
        let mut s: Vec<f32> = (0..40).map(|j| 400.0 + 0.3 * j as f32).collect();
        s[15] = 120.0;
        let mut f = filter();
        f.prepare(&s, 0.5);
        assert_eq!(f.judge(None, &s, None, 15, false, 8.0), RejectReason::Pulse);
        for j in [13, 14, 16, 17] {
            assert_eq!(f.judge(None, &s, None, j, false, 8.0), RejectReason::None, "beam {j}");
        }
    }

    #[test]
    fn noise_on_a_grazing_floor_is_no_edge() {
        // Range growing fast along the scan (grazing floor) with ±1.5 cm noise:
        // adjacent beams differ by less than 6σ, so nothing is a mixed pixel.
        let noise = [0.9, -1.2, 0.4, 1.5, -0.8, -1.5, 1.1, 0.2, -0.6, 1.3];
        let s: Vec<f32> = (0..40).map(|j| 300.0 + 1.5 * j as f32 + noise[j % 10]).collect();
        let mut f = filter();
        f.prepare(&s, 0.5);
        for j in 0..40 {
            assert_eq!(f.judge(None, &s, None, j, false, 8.0), RejectReason::None, "beam {j}");
        }
    }

    #[test]
    fn a_lone_return_among_no_echoes_is_isolated_unless_a_still_scene_confirms_it() {
        let mut s = vec![f32::NAN; 20];
        s[10] = 250.0;
        let mut f = filter();
        f.prepare(&s, 0.5);
        assert_eq!(f.judge(None, &s, None, 10, false, 8.0), RejectReason::Isolated);
        let prev = {
            let mut p = vec![f32::NAN; 20];
            p[10] = 251.0;
            p
        };
        assert_eq!(f.judge(Some(&prev), &s, None, 10, true, 8.0), RejectReason::None, "re-measured within 3 cm");
        assert_eq!(f.judge(Some(&prev), &s, None, 10, false, 8.0), RejectReason::Isolated, "moving: no confirmation");
    }

    #[test]
    fn still_scenes_also_need_a_confirming_cross_neighbour() {
        let s: Vec<f32> = (0..40).map(|j| 400.0 + 0.3 * j as f32).collect();
        let mut cur = s.clone();
        cur[12] += 4.5; // within the fits' pulse margin, but 4.5 cm off every neighbour
        let mut f = filter();
        f.prepare(&cur, 0.5);
        assert_eq!(f.judge(Some(&s), &cur, Some(&s), 12, true, 8.0), RejectReason::Isolated);
        assert_eq!(f.judge(Some(&s), &cur, Some(&s), 13, true, 8.0), RejectReason::None);
    }

    #[test]
    fn the_outlier_test_rejects_only_what_no_cross_neighbour_confirms() {
        let s: Vec<f32> = (0..40).map(|j| 400.0 + 0.3 * j as f32).collect();
        let mut cur = s.clone();
        cur[15] += 6.0; // off both fits, inside the pulse margin
        let on = EdgeFilterConfig { outlier_factor: 1.5, ..EdgeFilterConfig::default() };
        let mut f = EdgeAwareFilter::new(&on, 64);
        f.prepare(&cur, 0.5);
        assert_eq!(f.judge(None, &cur, None, 15, false, 4.0), RejectReason::Isolated);
        for j in [13, 14, 16, 17] {
            assert_eq!(f.judge(None, &cur, None, j, false, 4.0), RejectReason::None, "beam {j}");
        }
        // The scan before saw the same range at this beam: confirmed (Eq. 10).
        let mut before = s.clone();
        before[15] = cur[15] + 1.0;
        assert_eq!(f.judge(Some(&before), &cur, None, 15, false, 4.0), RejectReason::None);
        // Off (the default): kept, as before the test existed.
        let mut off = filter();
        off.prepare(&cur, 0.5);
        assert_eq!(off.judge(None, &cur, None, 15, false, 4.0), RejectReason::None);
    }
}
