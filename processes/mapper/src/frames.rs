//! From a range to a world point (docs/system.md §4, Eq. 1–3, 6–7).
//!
//! Sign conventions (docs/system.md §4): robot frame x forward, y left, z up on
//! the wheel-contact plane; table pitch γ_p positive *up* (so Eq. 2 takes
//! Rot(y, −γ_p): the standard right-hand Rot(y, θ) tips x down for θ > 0);
//! body pitch α positive nose-up (Eq. 6 takes Rot(y, −α)).
//!
//! The matrices are built from sines and cosines the caller computes once
//! per distinct angle (the pipeline reuses them while the angles repeat);
//! [`scanner_to_robot_homogeneous`] is the literal Eq. 2 product of 4 × 4
//! homogeneous matrices that the tests compare against. Eq. 3 (the
//! original's hand expansion, whose y row swaps cos λ and sin λ) is never
//! used: the product is computed.

use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, Vector3};
use tilt3d_config::MountConfig;

/// Eq. 1: the point of beam (ρ, λ) in the scanner frame O₂ (z₂ = 0 plane).
pub fn scan_plane_point(range_m: f64, lambda_rad: f64) -> Vector3<f64> {
    let (s, c) = lambda_rad.sin_cos();
    Vector3::new(range_m * c, range_m * s, 0.0)
}

/// Right-hand rotation about z by the angle with the given sine/cosine.
fn rot_z(s: f64, c: f64) -> Matrix3<f64> {
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Right-hand rotation about y; a positive angle tips +x down.
fn rot_y(s: f64, c: f64) -> Matrix3<f64> {
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Right-hand rotation about x.
fn rot_x(s: f64, c: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// A rigid transform `p ↦ R·p + t` (rotation part orthonormal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidTransform {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl RigidTransform {
    pub const IDENTITY: Self = Self {
        rotation: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(0.0, 0.0, 0.0),
    };

    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The inverse map `q ↦ Rᵀ(q − t)`.
    pub fn apply_inverse(&self, q: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (q - self.translation)
    }

    /// `self ∘ inner`: first `inner`, then `self`.
    pub fn compose(&self, inner: &RigidTransform) -> RigidTransform {
        RigidTransform {
            rotation: self.rotation * inner.rotation,
            translation: self.rotation * inner.translation + self.translation,
        }
    }

    /// The 4 × 4 homogeneous matrix.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }
}

/// Eq. 2: T_r = Trans(0,0,d₀) · Rot(z, γ_h) · Rot(y, −γ_p) · Trans(d₂, 0, d₁),
/// scanner frame O₂ → robot frame O_r.
pub fn scanner_to_robot(mount: &MountConfig, pan_rad: f64, pitch_rad: f64) -> RigidTransform {
    let (sh, ch) = pan_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    scanner_to_robot_sc(mount, sh, ch, sp, cp)
}

/// [`scanner_to_robot`] from precomputed sin/cos of γ_h and γ_p.
pub fn scanner_to_robot_sc(
    mount: &MountConfig,
    sin_pan: f64,
    cos_pan: f64,
    sin_pitch: f64,
    cos_pitch: f64,
) -> RigidTransform {
    // Rot(y, −γ_p): sin(−γ_p) = −sin γ_p.
    let r = rot_z(sin_pan, cos_pan) * rot_y(-sin_pitch, cos_pitch);
    let t = Vector3::new(0.0, 0.0, mount.d0_m) + r * Vector3::new(mount.d2_m, 0.0, mount.d1_m);
    RigidTransform { rotation: r, translation: t }
}

/// Eq. 2 as the literal product of homogeneous matrices (nalgebra's own
/// rotations), for cross-checking [`scanner_to_robot`].
pub fn scanner_to_robot_homogeneous(mount: &MountConfig, pan_rad: f64, pitch_rad: f64) -> Matrix4<f64> {
    Translation3::new(0.0, 0.0, mount.d0_m).to_homogeneous()
        * Rotation3::from_axis_angle(&Vector3::z_axis(), pan_rad).to_homogeneous()
        * Rotation3::from_axis_angle(&Vector3::y_axis(), -pitch_rad).to_homogeneous()
        * Translation3::new(mount.d2_m, 0.0, mount.d1_m).to_homogeneous()
}

/// Eq. 7: the tilt sensor's roll φ (against the horizontal plane) turned into
/// the roll φ′ about the already pitched x axis: φ′ = arcsin(sin φ / cos α).
/// `None` when |sin φ / cos α| > 1 (the pair is not a physical attitude: the
/// pose is unusable, never clamped into a guess).
pub fn roll_about_pitched_axis(roll_rad: f64, pitch_rad: f64) -> Option<f64> {
    let ratio = roll_rad.sin() / pitch_rad.cos();
    if !ratio.is_finite() || ratio.abs() > 1.0 {
        return None;
    }
    Some(ratio.asin())
}

/// A robot pose in the world frame (Eq. 6 inputs), angles in radians;
/// `roll_rad` is the tilt sensor's φ (Eq. 7 is applied inside).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldPose {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub heading_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
}

impl WorldPose {
    /// The Eq. 6 inputs of a pose as the wire carries it (degrees → radians).
    pub fn of(p: &tilt3d_shared_types::PoseStamped) -> Self {
        Self {
            x_m: p.x_m,
            y_m: p.y_m,
            z_m: p.z_m,
            heading_rad: p.heading_deg.to_radians(),
            pitch_rad: p.pitch_deg.to_radians(),
            roll_rad: p.roll_deg.to_radians(),
        }
    }
}

/// Eq. 6: T_w = Trans(x, y, z) · Rot(z, θ) · Rot(y, −α) · Rot(x, φ′), robot
/// frame → world frame, with φ′ from Eq. 7. `None` when Eq. 7 has no solution.
pub fn robot_to_world(pose: &WorldPose) -> Option<RigidTransform> {
    let roll_p = roll_about_pitched_axis(pose.roll_rad, pose.pitch_rad)?;
    let (sh, ch) = pose.heading_rad.sin_cos();
    let (sa, ca) = pose.pitch_rad.sin_cos();
    let (sr, cr) = roll_p.sin_cos();
    Some(robot_to_world_sc(pose.x_m, pose.y_m, pose.z_m, sh, ch, sa, ca, sr, cr))
}

/// [`robot_to_world`] from precomputed sin/cos of θ, α and φ′ (Eq. 7 applied).
#[allow(clippy::too_many_arguments)]
pub fn robot_to_world_sc(
    x_m: f64,
    y_m: f64,
    z_m: f64,
    sin_heading: f64,
    cos_heading: f64,
    sin_pitch: f64,
    cos_pitch: f64,
    sin_roll_p: f64,
    cos_roll_p: f64,
) -> RigidTransform {
    let r = rot_z(sin_heading, cos_heading) * rot_y(-sin_pitch, cos_pitch) * rot_x(sin_roll_p, cos_roll_p);
    RigidTransform { rotation: r, translation: Vector3::new(x_m, y_m, z_m) }
}

/// Eq. 6 as the literal product of homogeneous matrices, for cross-checks.
pub fn robot_to_world_homogeneous(pose: &WorldPose) -> Option<Matrix4<f64>> {
    let roll_p = roll_about_pitched_axis(pose.roll_rad, pose.pitch_rad)?;
    Some(
        Translation3::new(pose.x_m, pose.y_m, pose.z_m).to_homogeneous()
            * Rotation3::from_axis_angle(&Vector3::z_axis(), pose.heading_rad).to_homogeneous()
            * Rotation3::from_axis_angle(&Vector3::y_axis(), -pose.pitch_rad).to_homogeneous()
            * Rotation3::from_axis_angle(&Vector3::x_axis(), roll_p).to_homogeneous(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn mount() -> MountConfig {
        MountConfig { d0_m: 0.60, d1_m: 0.025, d2_m: 0.075 }
    }

    #[test]
    fn y_is_rho_sin_lambda_at_zero_table_angles() {
        // docs/system.md §4 check of the Eq. 3 typo: at γ_h = γ_p = 0, y_r = ρ sin λ.
        let t = scanner_to_robot(&mount(), 0.0, 0.0);
        for &(rho, lam_deg) in &[(1.0, 30.0), (4.0, -60.0), (2.5, 89.5), (7.0, 10.0)] {
            let lam = f64::to_radians(lam_deg);
            let p = t.apply(&scan_plane_point(rho, lam));
            assert!((p.y - rho * lam.sin()).abs() < 1e-12, "{p:?}");
            // And x_r = d₂ + ρ cos λ, z_r = d₀ + d₁.
            assert!((p.x - (0.075 + rho * lam.cos())).abs() < 1e-12);
            assert!((p.z - 0.625).abs() < 1e-12);
        }
    }

    #[test]
    fn pitched_down_45_sees_flat_ground_at_z_zero_for_every_floor_beam() {
        // docs/system.md §4: a scanner pitched to −45° at height d₀ sees flat
        // ground at z_r ≈ 0. Range to the floor along each beam, computed from
        // the scanner's height above the floor and the beam's depression.
        let m = mount();
        let pitch = f64::to_radians(-45.0);
        let t = scanner_to_robot(&m, 0.0, pitch);
        let origin = t.translation; // scanner centre O₂ in the robot frame
        let mut floor_beams = 0;
        for j in 0..361 {
            let lam = f64::to_radians(-90.0 + 0.5 * j as f64);
            let dir = t.rotation * Vector3::new(lam.cos(), lam.sin(), 0.0);
            if dir.z >= -1e-9 {
                continue; // parallel to or above the floor
            }
            let rho = -origin.z / dir.z;
            if rho > 80.0 {
                continue;
            }
            let p = t.apply(&scan_plane_point(rho, lam));
            assert!(p.z.abs() < 1e-9, "beam {j}: z = {}", p.z);
            floor_beams += 1;
        }
        assert!(floor_beams > 340, "{floor_beams}");
        // The centre beam hits the floor straight ahead: the scanner centre is
        // at z = d₀ + (d₁ − d₂)·sin45°... computed without the matrices:
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let z2 = m.d0_m + s * (m.d1_m - m.d2_m);
        let rho_centre = z2 / s;
        let p = t.apply(&scan_plane_point(rho_centre, 0.0));
        assert!(p.z.abs() < 1e-12 && p.y.abs() < 1e-12);
        assert!((p.x - (s * (m.d2_m + m.d1_m) + z2)).abs() < 1e-12);
    }

    #[test]
    fn pan_left_turns_the_forward_beam_to_plus_y() {
        let t = scanner_to_robot(&mount(), f64::to_radians(90.0), 0.0);
        let p = t.apply(&scan_plane_point(2.0, 0.0));
        assert!((p.y - 2.075).abs() < 1e-12 && p.x.abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn positive_pitch_looks_up() {
        let t = scanner_to_robot(&mount(), 0.0, f64::to_radians(10.0));
        let p = t.apply(&scan_plane_point(5.0, 0.0));
        assert!(p.z > 0.625 + 0.8, "{p:?}");
    }

    #[test]
    fn eq7_roll_compensation() {
        // Eq. 7 worked value: φ = 10°, α = 30°: φ′ = asin(0.17365/0.86603) = asin(0.20052) = 11.567°.
        let r = roll_about_pitched_axis(f64::to_radians(10.0), f64::to_radians(30.0)).unwrap();
        assert!((r.to_degrees() - 11.567).abs() < 1e-3, "{}", r.to_degrees());
        // Without pitch φ′ = φ.
        let r0 = roll_about_pitched_axis(f64::to_radians(7.0), 0.0).unwrap();
        assert!((r0.to_degrees() - 7.0).abs() < 1e-12);
        // A tilt-sensor pair with no attitude solution is refused, not clamped.
        assert!(roll_about_pitched_axis(f64::to_radians(60.0), f64::to_radians(60.0)).is_none());
        // The meaning: with φ′ the body's y axis makes exactly the measured roll
        // with the horizontal plane: asin(y_body · z_world) = φ.
        let pose = WorldPose {
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.0,
            heading_rad: 0.3,
            pitch_rad: f64::to_radians(30.0),
            roll_rad: f64::to_radians(10.0),
        };
        let tw = robot_to_world(&pose).unwrap();
        let y_body = tw.rotation * Vector3::y();
        // Rot(x, φ′) with positive φ′ lifts +y: the measured roll is the angle
        // of y_body above the horizontal.
        assert!((y_body.z.asin().to_degrees() - 10.0).abs() < 1e-9, "{}", y_body.z.asin().to_degrees());
        // And the body's x axis keeps the measured pitch.
        let x_body = tw.rotation * Vector3::x();
        assert!((x_body.z.asin().to_degrees() - 30.0).abs() < 1e-9);
    }

    #[test]
    fn nose_up_pitch_raises_points_ahead() {
        let pose = WorldPose {
            x_m: 1.0,
            y_m: 2.0,
            z_m: 0.0,
            heading_rad: 0.0,
            pitch_rad: f64::to_radians(5.0),
            roll_rad: 0.0,
        };
        let tw = robot_to_world(&pose).unwrap();
        let p = tw.apply(&Vector3::new(1.0, 0.0, 0.0));
        assert!(p.z > 0.08 && (p.x - 1.996).abs() < 1e-3, "{p:?}");
    }

    proptest! {
        #[test]
        fn transform_matches_the_homogeneous_product_and_inverts(
            pan in -150.0f64..150.0, pitch in -50.0f64..15.0,
            x in -100.0f64..100.0, y in -100.0f64..100.0, z in -1.0f64..1.0,
            heading in -720.0f64..720.0, body_pitch in -20.0f64..20.0, roll in -20.0f64..20.0,
            rho in 0.05f64..80.0, lam in -90.0f64..90.0,
        ) {
            let m = mount();
            let tr = scanner_to_robot(&m, pan.to_radians(), pitch.to_radians());
            let hr = scanner_to_robot_homogeneous(&m, pan.to_radians(), pitch.to_radians());
            prop_assert!((tr.to_homogeneous() - hr).abs().max() < 1e-12);
            let pose = WorldPose { x_m: x, y_m: y, z_m: z, heading_rad: heading.to_radians(), pitch_rad: body_pitch.to_radians(), roll_rad: roll.to_radians() };
            let tw = robot_to_world(&pose).unwrap();
            let hw = robot_to_world_homogeneous(&pose).unwrap();
            prop_assert!((tw.to_homogeneous() - hw).abs().max() < 1e-12);
            let full = tw.compose(&tr);
            let p2 = scan_plane_point(rho, lam.to_radians());
            let pw = full.apply(&p2);
            let hp = hw * hr * nalgebra::Vector4::new(p2.x, p2.y, p2.z, 1.0);
            prop_assert!((pw - hp.xyz()).norm() < 1e-9);
            let back = full.apply_inverse(&pw);
            prop_assert!((back - p2).norm() < 1e-9, "{back:?} vs {p2:?}");
            // Rigid: the distance from the scanner centre is the range.
            let centre = full.apply(&Vector3::zeros());
            prop_assert!(((pw - centre).norm() - rho).abs() < 1e-9);
        }
    }
}
