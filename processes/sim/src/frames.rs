//! The frame chain of docs/system.md §4, as the simulator's ground truth: scanner
//! plane → robot frame (Eq. 2) → world (Eq. 6–7).
//!
//! This is deliberately the simulator's own product of the matrices, not the
//! mapper's: the simulator is the reference the mapper is scored against, so
//! a sign error in one must show up as a map error rather than cancel out.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use tilt3d_config::MountConfig;
use tilt3d_sim_devices::BaseTruthSample;

/// Eq. 1: the unit direction of beam λ in the scanner frame O₂ (x₂ ahead,
/// y₂ to the left, the scan plane is z₂ = 0).
pub fn beam_direction_scanner(lambda_deg: f64) -> Vector3<f64> {
    let l = lambda_deg.to_radians();
    Vector3::new(l.cos(), l.sin(), 0.0)
}

/// Eq. 2: T_r = Trans(0,0,d₀) · Rot(z, γ_h) · Rot(y, −γ_p) · Trans(d₂, 0, d₁),
/// the scanner frame in the robot frame (pitch positive up, hence −γ_p).
pub fn scanner_to_robot(mount: &MountConfig, pan_deg: f64, pitch_deg: f64) -> Isometry3<f64> {
    let to_pan_axis = Isometry3::from_parts(Translation3::new(0.0, 0.0, mount.d0_m), UnitQuaternion::identity());
    let pan = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pan_deg.to_radians()),
    );
    let pitch = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -pitch_deg.to_radians()),
    );
    let to_scanner = Isometry3::from_parts(Translation3::new(mount.d2_m, 0.0, mount.d1_m), UnitQuaternion::identity());
    to_pan_axis * pan * pitch * to_scanner
}

/// Eq. 7: the roll about the already-pitched x axis, φ′ = arcsin(sin φ / cos α),
/// from the roll φ the tilt sensor measures against the horizontal plane.
pub fn roll_about_pitched_axis_rad(pitch_rad: f64, roll_rad: f64) -> f64 {
    (roll_rad.sin() / pitch_rad.cos()).clamp(-1.0, 1.0).asin()
}

/// Eq. 6: T_w = Trans(x, y, z) · Rot(z, θ) · Rot(y, −α) · Rot(x, φ′), the
/// robot frame in the world (pitch positive nose up, hence −α).
pub fn robot_to_world(x_m: f64, y_m: f64, z_m: f64, heading_deg: f64, pitch_deg: f64, roll_deg: f64) -> Isometry3<f64> {
    let alpha = pitch_deg.to_radians();
    let phi_p = roll_about_pitched_axis_rad(alpha, roll_deg.to_radians());
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading_deg.to_radians())
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -alpha)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), phi_p);
    Isometry3::from_parts(Translation3::new(x_m, y_m, z_m), rot)
}

/// The scanner frame in the world for a true base pose and table angles.
pub fn scanner_to_world(mount: &MountConfig, base: &BaseTruthSample, pan_deg: f64, pitch_deg: f64) -> Isometry3<f64> {
    robot_to_world(base.x_m, base.y_m, base.z_m, base.heading_deg, base.pitch_deg, base.roll_deg)
        * scanner_to_robot(mount, pan_deg, pitch_deg)
}

/// The pitch α (nose up) and roll φ (against the horizontal, as the tilt
/// sensor reports it) of a body standing on a plane with upward `normal`
/// while heading `heading_deg`: the inverse of Eq. 6–7 for z_r = normal.
pub fn pitch_roll_on_plane_deg(normal: &Vector3<f64>, heading_deg: f64) -> (f64, f64) {
    let n = normal.normalize();
    let (s, c) = heading_deg.to_radians().sin_cos();
    // The normal in the heading frame (Rot(z, −θ) n).
    let a = c * n.x + s * n.y;
    let b = -s * n.x + c * n.y;
    // Rot(y, −α) Rot(x, φ′) e_z = (−sin α cos φ′, −sin φ′, cos α cos φ′).
    let phi_p = (-b).clamp(-1.0, 1.0).asin();
    let alpha = (-a).atan2(n.z);
    // Eq. 7 backwards: sin φ = sin φ′ cos α.
    let phi = (phi_p.sin() * alpha.cos()).clamp(-1.0, 1.0).asin();
    (alpha.to_degrees(), phi.to_degrees())
}

/// Where a beam starts and which way it points, in the world.
pub fn beam_ray_world(scanner: &Isometry3<f64>, lambda_deg: f64) -> (Point3<f64>, Vector3<f64>) {
    (scanner * Point3::origin(), scanner * beam_direction_scanner(lambda_deg))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mount() -> MountConfig {
        MountConfig { d0_m: 0.60, d1_m: 0.025, d2_m: 0.075 }
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn eq2_level_scanner_y_is_rho_sin_lambda() {
        // docs/system.md §4 check: at γ_h = γ_p = 0, y_r = ρ sin λ.
        let t = scanner_to_robot(&mount(), 0.0, 0.0);
        let p = t * Point3::from(beam_direction_scanner(30.0) * 2.0);
        assert!(close(p.y, 2.0 * 30f64.to_radians().sin(), 1e-12), "{p}");
        assert!(close(p.x, 0.075 + 2.0 * 30f64.to_radians().cos(), 1e-12), "{p}");
        assert!(close(p.z, 0.625, 1e-12), "{p}");
    }

    #[test]
    fn eq2_pitched_down_45_sees_ground_ahead() {
        // Scanner centre at pitch −45°: Rot(y, 45°)(d₂, 0, d₁) + (0, 0, d₀).
        let t = scanner_to_robot(&mount(), 0.0, -45.0);
        let (o, d) = beam_ray_world(&t, 0.0);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(o.x, 0.1 * h, 1e-12) && close(o.z, 0.6 - 0.05 * h, 1e-12), "{o}");
        assert!(close(d.x, h, 1e-12) && close(d.z, -h, 1e-12), "{d}");
        // The straight-ahead beam meets z = 0 at ρ = z₀/sin 45° = 0.6·√2 − 0.05 = 0.798528 m.
        let rho = o.z / -d.z;
        assert!(close(rho, 0.798_528, 1e-6), "{rho}");
        let hit = o + d * rho;
        assert!(close(hit.x, 0.635_36, 1e-5) && close(hit.z, 0.0, 1e-12), "{hit}");
    }

    #[test]
    fn eq2_pan_turns_the_scanner_left() {
        let t = scanner_to_robot(&mount(), 90.0, 0.0);
        let (o, d) = beam_ray_world(&t, 0.0);
        assert!(close(o.x, 0.0, 1e-12) && close(o.y, 0.075, 1e-12));
        assert!(close(d.y, 1.0, 1e-12));
    }

    #[test]
    fn eq6_pitch_up_raises_the_forward_axis() {
        let t = robot_to_world(1.0, 2.0, 0.5, 90.0, 10.0, 0.0);
        let fwd = t * Vector3::x();
        assert!(close(fwd.z, 10f64.to_radians().sin(), 1e-12), "{fwd}");
        assert!(close(fwd.y, 10f64.to_radians().cos(), 1e-12), "{fwd}");
        let o = t * Point3::origin();
        assert!(close(o.x, 1.0, 1e-12) && close(o.y, 2.0, 1e-12) && close(o.z, 0.5, 1e-12));
    }

    #[test]
    fn eq7_roll_of_a_pitched_body() {
        // φ = 10° against the horizontal with α = 60°: φ′ = asin(sin10°/cos60°) = asin(0.347296) = 20.3220°.
        let p = roll_about_pitched_axis_rad(60f64.to_radians(), 10f64.to_radians()).to_degrees();
        assert!(close(p, 20.3220, 1e-4), "{p}");
        // The body's y axis then rises by sin φ against the horizontal.
        let t = robot_to_world(0.0, 0.0, 0.0, 0.0, 60.0, 10.0);
        let left = t * Vector3::y();
        assert!(close(left.z.asin().to_degrees(), 10.0, 1e-9), "{left}");
    }

    #[test]
    fn pitch_roll_on_plane_puts_z_r_on_the_normal() {
        for &(slope, dir, heading) in &[(10.0, 0.0, 0.0), (10.0, 0.0, 90.0), (15.0, 30.0, -70.0), (5.0, 200.0, 10.0)] {
            let k = f64::tan(f64::to_radians(slope));
            let (s, c) = f64::to_radians(dir).sin_cos();
            let n = Vector3::new(-k * c, -k * s, 1.0).normalize();
            let (pitch, roll) = pitch_roll_on_plane_deg(&n, heading);
            let t = robot_to_world(0.0, 0.0, 0.0, heading, pitch, roll);
            let z = t * Vector3::z();
            assert!((z - n).norm() < 1e-9, "slope {slope} dir {dir} heading {heading}: {z} vs {n}");
        }
        // Driving straight uphill on 10°: nose up 10°, no roll.
        let n = Vector3::new(-10f64.to_radians().tan(), 0.0, 1.0);
        let (pitch, roll) = pitch_roll_on_plane_deg(&n, 0.0);
        assert!(close(pitch, 10.0, 1e-9) && close(roll, 0.0, 1e-9));
    }
}
