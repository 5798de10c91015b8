//! Monte Carlo of the DAF trade-off (docs/system.md §7) through the real filter
//! (`daf::judge_beam`): per δ, the share of clean ranges lost, of mixed
//! pixels and of pulse noise rejected.
//!
//! Models (σ = Gaussian range noise, cm):
//! - clean: a smooth surface, the beam and its four cross neighbours all
//!   measure the same true range with independent noise σ;
//! - mixed pixel: a stationary edge at `fg_cm` with a background `depth_cm`
//!   behind it (experiment 1: 150 cm and 80 cm): the beam's spot straddles
//!   the edge and reports fg + u·depth, u ~ U(0, 1) drawn anew each scan
//!   (the same spot in scans i±1 is mixed too, with its own u); its in-scan
//!   neighbours see the foreground and the background; a beam counts as a
//!   mixed pixel only if it lies more than 3σ from both surfaces
//!   (docs/interfaces.md truth label 1);
//! - pulse noise: the beam's value replaced by a uniform range in
//!   30..3000 cm, neighbours clean; counted only if > 3σ from the truth.
#![allow(dead_code)]

use tilt3d_mapper::daf::{DafVerdict, judge_beam};

pub struct Rates {
    pub delta_cm: f64,
    pub clean_lost: f64,
    pub mixed_rejected: f64,
    pub pulse_rejected: f64,
}

pub struct Xs(pub u64);
impl Xs {
    pub fn u(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn g(&mut self) -> f64 {
        let (a, b) = (self.u().max(1e-300), self.u());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

fn rejected(prev: f64, cur_left: f64, cur: f64, cur_right: f64, next: f64, delta: f64) -> bool {
    let p = [prev as f32];
    let c = [cur_left as f32, cur as f32, cur_right as f32];
    let n = [next as f32];
    let pad = |v: &[f32]| [f32::NAN, v[0], f32::NAN];
    let (pp, nn) = (pad(&p), pad(&n));
    judge_beam(Some(&pp), &c, Some(&nn), 1, delta) == DafVerdict::Reject
}

pub fn measure(sigma_cm: f64, deltas_cm: &[f64], trials: usize, seed: u64) -> Vec<Rates> {
    let (fg, depth, range) = (150.0, 80.0, 400.0);
    let mut out = Vec::new();
    for &delta in deltas_cm {
        let mut rng = Xs(seed | 1);
        let (mut lost, mut mixed_n, mut mixed_rej, mut pulse_n, mut pulse_rej) =
            (0usize, 0usize, 0usize, 0usize, 0usize);
        for _ in 0..trials {
            let mut s = || range + sigma_cm * rng.g();
            let (a, b, c, d, e) = (s(), s(), s(), s(), s());
            lost += usize::from(rejected(a, b, c, d, e, delta));
            let mix = |rng: &mut Xs| fg + rng.u() * depth + sigma_cm * rng.g();
            let m = mix(&mut rng);
            if (m - fg).abs() > 3.0 * sigma_cm && (m - fg - depth).abs() > 3.0 * sigma_cm {
                mixed_n += 1;
                let (p, n) = (mix(&mut rng), mix(&mut rng));
                let (l, r) = (fg + sigma_cm * rng.g(), fg + depth + sigma_cm * rng.g());
                mixed_rej += usize::from(rejected(p, l, m, r, n, delta));
            }
            let spike = 30.0 + rng.u() * 2970.0;
            if (spike - range).abs() > 3.0 * sigma_cm {
                pulse_n += 1;
                let mut s = || range + sigma_cm * rng.g();
                let (p, l, r, n) = (s(), s(), s(), s());
                pulse_rej += usize::from(rejected(p, l, spike, r, n, delta));
            }
        }
        out.push(Rates {
            delta_cm: delta,
            clean_lost: lost as f64 / trials as f64,
            mixed_rejected: mixed_rej as f64 / mixed_n.max(1) as f64,
            pulse_rejected: pulse_rej as f64 / pulse_n.max(1) as f64,
        });
    }
    out
}
