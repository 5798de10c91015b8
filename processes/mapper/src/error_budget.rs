//! Height error budget (docs/system.md §4, Eq. 4–5).
//!
//! From Eq. 2 the height of a beam point in the robot frame is
//! z = d₀ + sin γ_p·(d₂ + ρ cos λ) + cos γ_p·d₁ (pan does not change z), so
//!
//! - ∂z/∂ρ   = sin γ_p · cos λ
//! - ∂z/∂λ   = −sin γ_p · ρ sin λ
//! - ∂z/∂γ_p = cos γ_p · (d₂ + ρ cos λ) − sin γ_p · d₁
//!
//! and Eq. 5 bounds |Δz| by the sum of the magnitudes of the three terms
//! with Δρ = σ_system, Δλ = the mixed-pixel band, Δγ_p = the table's
//! repeatability.

use tilt3d_config::MountConfig;

/// Δρ of Eq. 5: σ_system for ranges ≤ 5 m (docs/system.md §1 table), cm.
pub const DELTA_RANGE_CM: f64 = 3.0;
/// Δλ of Eq. 5: the 0.19° mixed-pixel band, radians (3.48·10⁻³).
pub const DELTA_LAMBDA_RAD: f64 = 3.48e-3;
/// Δγ_p of Eq. 5: the table's 0.01° repeatability, radians (1.74·10⁻⁴).
pub const DELTA_PITCH_RAD: f64 = 1.74e-4;

/// The three uncertainties of Eq. 4.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorInputs {
    pub delta_range_cm: f64,
    pub delta_lambda_rad: f64,
    pub delta_pitch_rad: f64,
}

impl Default for ErrorInputs {
    fn default() -> Self {
        Self { delta_range_cm: DELTA_RANGE_CM, delta_lambda_rad: DELTA_LAMBDA_RAD, delta_pitch_rad: DELTA_PITCH_RAD }
    }
}

/// Eq. 4–5: |Δz| in cm for a beam of range ρ (cm) at polar angle λ with the
/// table pitched to γ_p, given the mount offsets.
pub fn height_error_cm(
    mount: &MountConfig,
    range_cm: f64,
    lambda_rad: f64,
    pitch_rad: f64,
    inputs: &ErrorInputs,
) -> f64 {
    let (sl, cl) = lambda_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    height_error_cm_sc(mount, range_cm, sl, cl, sp, cp, inputs)
}

/// [`height_error_cm`] from precomputed sin/cos of λ and γ_p.
pub fn height_error_cm_sc(
    mount: &MountConfig,
    range_cm: f64,
    sin_lambda: f64,
    cos_lambda: f64,
    sin_pitch: f64,
    cos_pitch: f64,
    inputs: &ErrorInputs,
) -> f64 {
    let d1_cm = mount.d1_m * 100.0;
    let d2_cm = mount.d2_m * 100.0;
    let dz_drho = sin_pitch * cos_lambda;
    let dz_dlambda = -sin_pitch * range_cm * sin_lambda;
    let dz_dpitch = cos_pitch * (d2_cm + range_cm * cos_lambda) - sin_pitch * d1_cm;
    dz_drho.abs() * inputs.delta_range_cm
        + dz_dlambda.abs() * inputs.delta_lambda_rad
        + dz_dpitch.abs() * inputs.delta_pitch_rad
}

#[cfg(test)]
mod tests {
    use super::*;

    fn original_mount() -> MountConfig {
        MountConfig { d0_m: 0.6, d1_m: 0.025, d2_m: 0.075 }
    }

    #[test]
    fn eq5_worked_values_at_minus_45() {
        let m = original_mount();
        let p = f64::to_radians(-45.0);
        let e = ErrorInputs::default();
        let at_1m = height_error_cm(&m, 100.0, 0.0, p, &e);
        let at_4m = height_error_cm(&m, 400.0, 0.0, p, &e);
        // Eq. 5 gives 2.1349 and 2.1717 cm; docs/system.md quotes them to two
        // decimals as 2.14 and 2.17 (2.1349 ≈ 2.135 ↑ 2.14).
        assert!((at_1m - 2.1349).abs() < 5e-4, "{at_1m}");
        assert!((at_1m - 2.14).abs() < 0.0055, "{at_1m}");
        assert!((at_4m - 2.17).abs() < 0.005, "{at_4m}");
        // "≤ 2.2 cm up to ~8 m" (to the one decimal the doc quotes): Eq. 5 with
        // Δρ = 3 cm grows 0.0123 cm per metre, 2.20 at 6.3 m, 2.22 at 8 m.
        for r in (20..=800).step_by(20) {
            let dz = height_error_cm(&m, f64::from(r), 0.0, p, &e);
            assert!((dz * 10.0).round() / 10.0 <= 2.2, "{r} cm: {dz}");
        }
        assert!(height_error_cm(&m, 800.0, 0.0, p, &e) < 2.23);
    }

    #[test]
    fn partials_match_finite_differences_of_eq2() {
        // The closed-form partials above against numerical derivatives of the
        // frame product (frames.rs), so the budget follows Eq. 2 and not a
        // hand expansion.
        use crate::frames::{scan_plane_point, scanner_to_robot};
        let m = original_mount();
        let z = |rho_cm: f64, lam: f64, pitch: f64| {
            scanner_to_robot(&m, 0.3, pitch).apply(&scan_plane_point(rho_cm / 100.0, lam)).z * 100.0
        };
        let (rho, lam, pitch) = (350.0, 0.4, f64::to_radians(-30.0));
        let h = 1e-6;
        let dr = (z(rho + h, lam, pitch) - z(rho - h, lam, pitch)) / (2.0 * h);
        let dl = (z(rho, lam + h, pitch) - z(rho, lam - h, pitch)) / (2.0 * h);
        let dp = (z(rho, lam, pitch + h) - z(rho, lam, pitch - h)) / (2.0 * h);
        let only = |a: f64, b: f64, c: f64| {
            height_error_cm(
                &m,
                rho,
                lam,
                pitch,
                &ErrorInputs { delta_range_cm: a, delta_lambda_rad: b, delta_pitch_rad: c },
            )
        };
        assert!((only(1.0, 0.0, 0.0) - dr.abs()).abs() < 1e-5, "{dr}");
        assert!((only(0.0, 1.0, 0.0) - dl.abs()).abs() < 1e-3, "{dl}");
        assert!((only(0.0, 0.0, 1.0) - dp.abs()).abs() < 1e-3, "{dp}");
    }
}
