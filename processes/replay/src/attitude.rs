//! The robot attitude of Eq. 6–7 read back from a rotation (3DTK poses,
//! recordings).

use nalgebra::Matrix3;

/// Eq. 6–7 inverted: the heading θ, pitch α and tilt-sensor roll φ (all in
/// degrees) whose `Trans · Rot(z, θ) · Rot(y, −α) · Rot(x, φ′)` has the
/// rotation `r`, with φ′ = arcsin(sin φ / cos α) (Eq. 7). From the product:
/// r₂₀ = sin α, r₂₁ = cos α sin φ′, r₂₂ = cos α cos φ′,
/// r₁₀ = sin θ cos α, r₀₀ = cos θ cos α; and sin φ = sin φ′ cos α.
/// `None` at |α| ≈ 90° (heading and roll are not separable there).
pub fn eq6_angles_deg(r: &Matrix3<f64>) -> Option<(f64, f64, f64)> {
    let sin_pitch = r[(2, 0)].clamp(-1.0, 1.0);
    let pitch = sin_pitch.asin();
    let cos_pitch = pitch.cos();
    if cos_pitch < 1e-6 || !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let heading = r[(1, 0)].atan2(r[(0, 0)]);
    let roll_p = r[(2, 1)].atan2(r[(2, 2)]);
    let roll = (roll_p.sin() * cos_pitch).clamp(-1.0, 1.0).asin();
    Some((heading.to_degrees(), pitch.to_degrees(), roll.to_degrees()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_mapper::frames::{WorldPose, robot_to_world};

    #[test]
    fn eq6_angles_rebuild_the_rotation() {
        for &(h, p, r) in &[(30.0, 5.0, -3.0), (-170.0, -12.0, 8.0), (0.4, 0.7, -0.3), (95.0, 0.0, 0.0)] {
            let pose = WorldPose {
                x_m: 0.0,
                y_m: 0.0,
                z_m: 0.0,
                heading_rad: f64::to_radians(h),
                pitch_rad: f64::to_radians(p),
                roll_rad: f64::to_radians(r),
            };
            let t = robot_to_world(&pose).unwrap();
            let (h2, p2, r2) = eq6_angles_deg(&t.rotation).unwrap();
            assert!((h2 - h).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && (r2 - r).abs() < 1e-9, "{h2} {p2} {r2}");
        }
        let looking_up = Matrix3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
        assert!(eq6_angles_deg(&looking_up).is_none());
    }
}
