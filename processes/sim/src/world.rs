//! The simulated world of a scenario and exact ray casting against it:
//! ground plane (flat or sloped), boxes with yaw, vertical cylinders, walls
//! (vertical slabs with thickness) and pedestrians (cylinders walking their
//! path back and forth).
//!
//! Objects stand on the ground: their base is the ground height under their
//! footprint centre, their top that plus their height. On a slope the solid
//! reaches below the ground plane so that no gap opens under the downhill
//! edge; the ground hides that part from any ray that starts above it.

use nalgebra::{Point3, Vector3};

use crate::scenario::Scenario;

/// Reflectivity of the ground (grey concrete / asphalt), 0..1.
pub const GROUND_REFLECTIVITY: f64 = 0.3;

/// Rays start this far beyond their origin (metres), so a surface the ray
/// starts on does not count as hit.
const RAY_EPS_M: f64 = 1e-9;

/// What kind of surface a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SurfaceKind {
    Ground,
    Box,
    Cylinder,
    Wall,
    Pedestrian,
}

/// One surface of the world: kind and index into the scenario's list.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SurfaceId {
    pub kind: SurfaceKind,
    pub index: u16,
}

impl SurfaceId {
    pub const GROUND: SurfaceId = SurfaceId { kind: SurfaceKind::Ground, index: 0 };
}

/// The first surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray origin, metres.
    pub range_m: f64,
    /// Unit surface normal at the hit, pointing back against the ray.
    pub normal: Vector3<f64>,
    pub reflectivity: f64,
    pub surface: SurfaceId,
}

impl Hit {
    /// cos of the angle of incidence between the ray and the surface normal.
    pub fn cos_incidence(&self, dir: &Vector3<f64>) -> f64 {
        self.normal.dot(dir).abs()
    }
}

/// The ground plane z = tan(slope)·(x cos dir + y sin dir), through the origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ground {
    /// tan(slope_deg).
    rise: f64,
    /// Unit horizontal direction of the rise.
    ux: f64,
    uy: f64,
    /// Unit upward normal.
    normal: Vector3<f64>,
}

impl Ground {
    pub fn new(slope_deg: f64, slope_dir_deg: f64) -> Self {
        let rise = slope_deg.to_radians().tan();
        let (uy, ux) = slope_dir_deg.to_radians().sin_cos();
        Self { rise, ux, uy, normal: Vector3::new(-rise * ux, -rise * uy, 1.0).normalize() }
    }

    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.rise * (x_m * self.ux + y_m * self.uy)
    }

    /// Unit upward normal.
    pub fn normal(&self) -> Vector3<f64> {
        self.normal
    }

    /// How far a footprint of `radius_m` around a point dips below that
    /// point's ground height.
    fn dip_m(&self, radius_m: f64) -> f64 {
        self.rise.abs() * radius_m
    }

    fn cast(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let nd = self.normal.dot(d);
        if nd >= 0.0 {
            return None;
        }
        let t = -(self.normal.dot(&o.coords)) / nd;
        (t > RAY_EPS_M).then_some(t)
    }
}

/// A box rotated by yaw about its vertical centre line (boxes and walls).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prism {
    pub center: [f64; 2],
    /// Half length along the box's own x and y.
    pub half: [f64; 2],
    /// cos and sin of the yaw.
    cos_yaw: f64,
    sin_yaw: f64,
    pub z_min_m: f64,
    pub z_top_m: f64,
    pub reflectivity: f64,
}

impl Prism {
    fn new(ground: &Ground, center: [f64; 2], size: [f64; 2], height_m: f64, yaw_rad: f64, reflectivity: f64) -> Self {
        let (sin_yaw, cos_yaw) = yaw_rad.sin_cos();
        let base = ground.height_m(center[0], center[1]);
        let dip = ground.dip_m(0.5 * size[0].hypot(size[1]));
        Self {
            center,
            half: [0.5 * size[0], 0.5 * size[1]],
            cos_yaw,
            sin_yaw,
            z_min_m: base - dip,
            z_top_m: base + height_m,
            reflectivity,
        }
    }

    /// World (x, y) in the box's own horizontal frame.
    fn local_xy(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.center[0], y - self.center[1]);
        (self.cos_yaw * dx + self.sin_yaw * dy, -self.sin_yaw * dx + self.cos_yaw * dy)
    }

    /// Whether the footprint, grown by `margin_m`, contains (x, y).
    pub fn contains_xy(&self, x: f64, y: f64, margin_m: f64) -> bool {
        let (lx, ly) = self.local_xy(x, y);
        lx.abs() <= self.half[0] + margin_m && ly.abs() <= self.half[1] + margin_m
    }

    /// Slab test in the box frame; the normal of the entry face.
    fn cast(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (ox, oy) = self.local_xy(o.x, o.y);
        let dx = self.cos_yaw * d.x + self.sin_yaw * d.y;
        let dy = -self.sin_yaw * d.x + self.cos_yaw * d.y;
        let lo = [-self.half[0], -self.half[1], self.z_min_m];
        let hi = [self.half[0], self.half[1], self.z_top_m];
        let org = [ox, oy, o.z];
        let dir = [dx, dy, d.z];
        let mut t_enter = f64::NEG_INFINITY;
        let mut t_exit = f64::INFINITY;
        let mut enter_axis = 0usize;
        for a in 0..3 {
            if dir[a].abs() < 1e-15 {
                if org[a] < lo[a] || org[a] > hi[a] {
                    return None;
                }
                continue;
            }
            let t1 = (lo[a] - org[a]) / dir[a];
            let t2 = (hi[a] - org[a]) / dir[a];
            let (near, far) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if near > t_enter {
                t_enter = near;
                enter_axis = a;
            }
            t_exit = t_exit.min(far);
        }
        // A ray starting inside a solid sees nothing of it (never in a valid scene).
        if t_enter > t_exit || t_enter <= RAY_EPS_M {
            return None;
        }
        let sign = -dir[enter_axis].signum();
        let normal = match enter_axis {
            0 => Vector3::new(sign * self.cos_yaw, sign * self.sin_yaw, 0.0),
            1 => Vector3::new(-sign * self.sin_yaw, sign * self.cos_yaw, 0.0),
            _ => Vector3::new(0.0, 0.0, sign),
        };
        Some((t_enter, normal))
    }
}

/// A vertical cylinder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerticalCylinder {
    pub center: [f64; 2],
    pub radius_m: f64,
    pub z_min_m: f64,
    pub z_top_m: f64,
    pub reflectivity: f64,
}

impl VerticalCylinder {
    fn new(ground: &Ground, center: [f64; 2], radius_m: f64, height_m: f64, reflectivity: f64) -> Self {
        let base = ground.height_m(center[0], center[1]);
        Self { center, radius_m, z_min_m: base - ground.dip_m(radius_m), z_top_m: base + height_m, reflectivity }
    }

    pub fn contains_xy(&self, x: f64, y: f64, margin_m: f64) -> bool {
        (x - self.center[0]).hypot(y - self.center[1]) <= self.radius_m + margin_m
    }

    fn cast(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (px, py) = (o.x - self.center[0], o.y - self.center[1]);
        let r2 = self.radius_m * self.radius_m;
        if px * px + py * py < r2 && o.z > self.z_min_m && o.z < self.z_top_m {
            return None;
        }
        let mut best: Option<(f64, Vector3<f64>)> = None;
        let a = d.x * d.x + d.y * d.y;
        if a > 1e-18 {
            let b = 2.0 * (px * d.x + py * d.y);
            let c = px * px + py * py - r2;
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let z = o.z + t * d.z;
                if t > RAY_EPS_M && z >= self.z_min_m && z <= self.z_top_m {
                    let n = Vector3::new(px + t * d.x, py + t * d.y, 0.0) / self.radius_m;
                    best = Some((t, n));
                }
            }
        }
        if d.z < 0.0 && o.z > self.z_top_m {
            let t = (self.z_top_m - o.z) / d.z;
            let (hx, hy) = (px + t * d.x, py + t * d.y);
            if t > RAY_EPS_M && hx * hx + hy * hy <= r2 && best.is_none_or(|(tb, _)| t < tb) {
                best = Some((t, Vector3::z()));
            }
        }
        best
    }
}

/// A pedestrian: a cylinder whose centre walks a polyline back and forth.
#[derive(Debug, Clone, PartialEq)]
pub struct Walker {
    path: Vec<[f64; 2]>,
    /// Path length from the first point to each point.
    along_m: Vec<f64>,
    speed_mps: f64,
    radius_m: f64,
    height_m: f64,
    reflectivity: f64,
}

impl Walker {
    /// The centre at scenario time `t_s` (ping-pong along the path).
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        let total = *self.along_m.last().unwrap_or(&0.0);
        if total <= 0.0 || self.speed_mps <= 0.0 {
            return self.path[0];
        }
        let mut s = (self.speed_mps * t_s.max(0.0)).rem_euclid(2.0 * total);
        if s > total {
            s = 2.0 * total - s;
        }
        let k = self.along_m.partition_point(|&a| a <= s).clamp(1, self.path.len() - 1);
        let (a0, a1) = (self.along_m[k - 1], self.along_m[k]);
        let f = if a1 > a0 { (s - a0) / (a1 - a0) } else { 0.0 };
        let (p, q) = (self.path[k - 1], self.path[k]);
        [p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])]
    }

    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// The body at scenario time `t_s`, standing on the ground where it is.
    pub fn body_at(&self, ground: &Ground, t_s: f64) -> VerticalCylinder {
        VerticalCylinder::new(ground, self.position_at(t_s), self.radius_m, self.height_m, self.reflectivity)
    }

    /// Every point the walker's centre passes.
    pub fn path(&self) -> &[[f64; 2]] {
        &self.path
    }
}

/// A static object the metrics score the map against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Footprint {
    Prism(Prism),
    Circle(VerticalCylinder),
}

impl Footprint {
    pub fn contains_xy(&self, x: f64, y: f64, margin_m: f64) -> bool {
        match self {
            Self::Prism(p) => p.contains_xy(x, y, margin_m),
            Self::Circle(c) => c.contains_xy(x, y, margin_m),
        }
    }

    pub fn top_m(&self) -> f64 {
        match self {
            Self::Prism(p) => p.z_top_m,
            Self::Circle(c) => c.z_top_m,
        }
    }
}

/// A static object with its height above the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StaticObject {
    pub surface: SurfaceId,
    pub height_m: f64,
    pub footprint: Footprint,
}

/// The world of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub ground: Ground,
    boxes: Vec<Prism>,
    cylinders: Vec<VerticalCylinder>,
    walls: Vec<Prism>,
    pedestrians: Vec<Walker>,
    objects: Vec<StaticObject>,
}

impl World {
    pub fn from_scenario(s: &Scenario) -> Self {
        let ground = Ground::new(s.ground.slope_deg, s.ground.slope_dir_deg);
        let boxes: Vec<Prism> = s
            .boxes
            .iter()
            .map(|b| {
                Prism::new(&ground, b.center, [b.size[0], b.size[1]], b.size[2], b.yaw_deg.to_radians(), b.reflectivity)
            })
            .collect();
        let cylinders: Vec<VerticalCylinder> = s
            .cylinders
            .iter()
            .map(|c| VerticalCylinder::new(&ground, c.center, c.radius_m, c.height_m, c.reflectivity))
            .collect();
        let walls: Vec<Prism> = s
            .walls
            .iter()
            .map(|w| {
                let (dx, dy) = (w.to[0] - w.from[0], w.to[1] - w.from[1]);
                let center = [0.5 * (w.from[0] + w.to[0]), 0.5 * (w.from[1] + w.to[1])];
                Prism::new(&ground, center, [dx.hypot(dy), w.thickness_m], w.height_m, dy.atan2(dx), w.reflectivity)
            })
            .collect();
        let pedestrians = s
            .pedestrians
            .iter()
            .map(|p| {
                let mut along = Vec::with_capacity(p.path.len());
                let mut acc = 0.0;
                for (i, q) in p.path.iter().enumerate() {
                    if i > 0 {
                        acc += (q[0] - p.path[i - 1][0]).hypot(q[1] - p.path[i - 1][1]);
                    }
                    along.push(acc);
                }
                Walker {
                    path: p.path.clone(),
                    along_m: along,
                    speed_mps: p.speed_mps,
                    radius_m: p.radius_m,
                    height_m: p.height_m,
                    reflectivity: p.reflectivity,
                }
            })
            .collect();
        let mut objects = Vec::new();
        for (i, (b, spec)) in boxes.iter().zip(&s.boxes).enumerate() {
            objects.push(StaticObject {
                surface: SurfaceId { kind: SurfaceKind::Box, index: i as u16 },
                height_m: spec.size[2],
                footprint: Footprint::Prism(*b),
            });
        }
        for (i, (c, spec)) in cylinders.iter().zip(&s.cylinders).enumerate() {
            objects.push(StaticObject {
                surface: SurfaceId { kind: SurfaceKind::Cylinder, index: i as u16 },
                height_m: spec.height_m,
                footprint: Footprint::Circle(*c),
            });
        }
        for (i, (w, spec)) in walls.iter().zip(&s.walls).enumerate() {
            objects.push(StaticObject {
                surface: SurfaceId { kind: SurfaceKind::Wall, index: i as u16 },
                height_m: spec.height_m,
                footprint: Footprint::Prism(*w),
            });
        }
        Self { ground, boxes, cylinders, walls, pedestrians, objects }
    }

    /// The static objects (boxes, cylinders, walls), in that order.
    pub fn static_objects(&self) -> &[StaticObject] {
        &self.objects
    }

    pub fn pedestrians(&self) -> &[Walker] {
        &self.pedestrians
    }

    /// The first surface along the unit ray `dir` from `origin` at scenario
    /// time `t_s` (pedestrians move).
    pub fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, t_s: f64) -> Option<Hit> {
        let mut best = self.cast_static(origin, dir);
        for (i, p) in self.pedestrians.iter().enumerate() {
            let body = p.body_at(&self.ground, t_s);
            Self::consider_pedestrian(&mut best, i, &body, origin, dir);
        }
        best
    }

    /// The same as [`World::cast`] with the pedestrians' bodies already
    /// placed for the instant (see [`World::pedestrian_bodies`]): the rays of
    /// one beam's spot share their time.
    pub fn cast_with_bodies(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        bodies: &[VerticalCylinder],
    ) -> Option<Hit> {
        let mut best = self.cast_static(origin, dir);
        for (i, body) in bodies.iter().enumerate() {
            Self::consider_pedestrian(&mut best, i, body, origin, dir);
        }
        best
    }

    /// The pedestrians' bodies at scenario time `t_s`, into `out` (cleared).
    pub fn pedestrian_bodies(&self, t_s: f64, out: &mut Vec<VerticalCylinder>) {
        out.clear();
        out.extend(self.pedestrians.iter().map(|p| p.body_at(&self.ground, t_s)));
    }

    fn consider_pedestrian(
        best: &mut Option<Hit>,
        i: usize,
        body: &VerticalCylinder,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
    ) {
        if let Some((t, normal)) = body.cast(origin, dir)
            && best.is_none_or(|b| t < b.range_m)
        {
            *best = Some(Hit {
                range_m: t,
                normal,
                reflectivity: body.reflectivity,
                surface: SurfaceId { kind: SurfaceKind::Pedestrian, index: i as u16 },
            });
        }
    }

    /// The first static surface (ground, boxes, cylinders, walls).
    fn cast_static(&self, origin: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        let mut best: Option<Hit> = self.ground.cast(origin, dir).map(|t| Hit {
            range_m: t,
            normal: self.ground.normal,
            reflectivity: GROUND_REFLECTIVITY,
            surface: SurfaceId::GROUND,
        });
        let mut consider = |hit: Option<(f64, Vector3<f64>)>, reflectivity: f64, surface: SurfaceId| {
            if let Some((t, normal)) = hit
                && best.is_none_or(|b| t < b.range_m)
            {
                best = Some(Hit { range_m: t, normal, reflectivity, surface });
            }
        };
        for (i, b) in self.boxes.iter().enumerate() {
            consider(b.cast(origin, dir), b.reflectivity, SurfaceId { kind: SurfaceKind::Box, index: i as u16 });
        }
        for (i, c) in self.cylinders.iter().enumerate() {
            consider(c.cast(origin, dir), c.reflectivity, SurfaceId { kind: SurfaceKind::Cylinder, index: i as u16 });
        }
        for (i, w) in self.walls.iter().enumerate() {
            consider(w.cast(origin, dir), w.reflectivity, SurfaceId { kind: SurfaceKind::Wall, index: i as u16 });
        }
        best
    }

    /// The true height of the static surface at (x, y): the highest object
    /// top whose footprint covers the point, else the ground.
    pub fn static_surface_height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.objects
            .iter()
            .filter(|o| o.footprint.contains_xy(x_m, y_m, 0.0))
            .map(|o| o.footprint.top_m())
            .fold(self.ground.height_m(x_m, y_m), f64::max)
    }

    /// Whether (x, y) lies within `margin_m` of any static object's footprint.
    pub fn near_static_object(&self, x_m: f64, y_m: f64, margin_m: f64) -> bool {
        self.objects.iter().any(|o| o.footprint.contains_xy(x_m, y_m, margin_m))
    }

    /// Whether (x, y) lies within `margin_m` of anywhere a pedestrian's body
    /// passes during the run (its path swept by its radius).
    pub fn near_pedestrian_path(&self, x_m: f64, y_m: f64, margin_m: f64) -> bool {
        self.pedestrians.iter().any(|p| {
            let reach = p.radius_m() + margin_m;
            if p.path.len() == 1 {
                return (x_m - p.path[0][0]).hypot(y_m - p.path[0][1]) <= reach;
            }
            p.path.windows(2).any(|w| distance_to_segment(x_m, y_m, w[0], w[1]) <= reach)
        })
    }
}

/// Distance from (x, y) to the segment a–b.
pub fn distance_to_segment(x: f64, y: f64, a: [f64; 2], b: [f64; 2]) -> f64 {
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len2 = ex * ex + ey * ey;
    let f = if len2 > 0.0 { (((x - a[0]) * ex + (y - a[1]) * ey) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (x - a[0] - f * ex).hypot(y - a[1] - f * ey)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world(extra: &str) -> World {
        let text = format!("name = \"t\"\nduration_s = 1.0\n{extra}");
        World::from_scenario(&Scenario::from_toml_str(&text, "t").unwrap())
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn flat_ground_range_is_height_over_sine() {
        let w = world("");
        let o = Point3::new(0.0, 0.0, 0.6);
        let d = Vector3::new(1.0, 0.0, -1.0).normalize();
        let h = w.cast(&o, &d, 0.0).unwrap();
        assert!(close(h.range_m, 0.6 * 2f64.sqrt()), "{}", h.range_m);
        assert_eq!(h.surface, SurfaceId::GROUND);
        assert!(close(h.cos_incidence(&d), std::f64::consts::FRAC_1_SQRT_2));
        // Level and upward rays never meet flat ground.
        assert!(w.cast(&o, &Vector3::x(), 0.0).is_none());
    }

    #[test]
    fn sloped_ground_rises_along_its_direction() {
        let w = world("[ground]\nslope_deg = 10.0\nslope_dir_deg = 90.0\n");
        assert!(close(w.ground.height_m(0.0, 2.0), 2.0 * 10f64.to_radians().tan()));
        assert!(close(w.ground.height_m(5.0, 0.0), 0.0));
        // A level ray along +y at 0.5 m meets the rising ground at y = 0.5 / tan 10°.
        let h = w.cast(&Point3::new(0.0, 0.0, 0.5), &Vector3::y(), 0.0).unwrap();
        assert!(close(h.range_m, 0.5 / 10f64.to_radians().tan()), "{}", h.range_m);
    }

    #[test]
    fn box_front_face_and_top() {
        let w = world("[[box]]\ncenter = [2.0, 0.0]\nsize = [0.4, 1.0, 0.5]\n");
        let h = w.cast(&Point3::new(0.0, 0.0, 0.25), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 1.8), "{}", h.range_m);
        assert!((h.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert_eq!(h.surface.kind, SurfaceKind::Box);
        // Straight down onto the top.
        let h = w.cast(&Point3::new(2.1, 0.3, 1.0), &-Vector3::z(), 0.0).unwrap();
        assert!(close(h.range_m, 0.5) && h.normal.z > 0.99);
        // Above the box the ray passes.
        let h = w.cast(&Point3::new(0.0, 0.0, 0.6), &Vector3::x(), 0.0);
        assert!(h.is_none());
    }

    #[test]
    fn yawed_box_is_hit_on_its_rotated_face() {
        // A 1 m × 1 m box rotated 45°: its corner points at the origin, 2 − √0.5 m away.
        let w = world("[[box]]\ncenter = [2.0, 0.0]\nsize = [1.0, 1.0, 0.5]\nyaw_deg = 45.0\n");
        let h = w.cast(&Point3::new(0.0, 0.0, 0.2), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 2.0 - 0.5f64.sqrt()), "{}", h.range_m);
        // Slightly left of the corner the ray meets the face whose normal points back and left.
        let h = w.cast(&Point3::new(0.0, 0.1, 0.2), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 2.0 - 0.5f64.sqrt() + 0.1), "{}", h.range_m);
        assert!((h.normal - Vector3::new(-1.0, 1.0, 0.0).normalize()).norm() < 1e-9, "{}", h.normal);
    }

    #[test]
    fn cylinder_side_and_cap() {
        let w = world("[[cylinder]]\ncenter = [3.0, 0.0]\nradius_m = 0.5\nheight_m = 1.0\n");
        let h = w.cast(&Point3::new(0.0, 0.0, 0.5), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 2.5) && (h.normal + Vector3::x()).norm() < 1e-12);
        // Off-centre: the side at y = 0.3 lies at x = 3 − 0.4.
        let h = w.cast(&Point3::new(0.0, 0.3, 0.5), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 2.6), "{}", h.range_m);
        let h = w.cast(&Point3::new(3.2, 0.0, 2.0), &-Vector3::z(), 0.0).unwrap();
        assert!(close(h.range_m, 1.0) && h.normal.z > 0.99);
        // Tangent-missing ray.
        assert!(w.cast(&Point3::new(0.0, 0.51, 0.5), &Vector3::x(), 0.0).is_none());
    }

    #[test]
    fn wall_is_a_slab_of_its_thickness_between_its_points() {
        let w = world("[[wall]]\nfrom = [2.0, -1.0]\nto = [2.0, 1.0]\nheight_m = 1.0\nthickness_m = 0.1\n");
        let h = w.cast(&Point3::new(0.0, 0.5, 0.5), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 1.95), "{}", h.range_m);
        assert_eq!(h.surface.kind, SurfaceKind::Wall);
        // The wall ends at y = 1.
        assert!(w.cast(&Point3::new(0.0, 1.01, 0.5), &Vector3::x(), 0.0).is_none());
        // Diagonal wall: from (1,1) to (3,3), seen from the origin along +y at x = 2.
        let w = world("[[wall]]\nfrom = [1.0, 1.0]\nto = [3.0, 3.0]\nheight_m = 1.0\nthickness_m = 0.2\n");
        let h = w.cast(&Point3::new(2.0, 0.0, 0.5), &Vector3::y(), 0.0).unwrap();
        assert!(close(h.range_m, 2.0 - 0.1 * 2f64.sqrt()), "{}", h.range_m);
    }

    #[test]
    fn pedestrian_walks_back_and_forth() {
        let w = world(
            "[[pedestrian]]\npath = [[5.0, -2.0], [5.0, 2.0]]\nspeed_mps = 1.0\nradius_m = 0.25\nheight_m = 1.7\n",
        );
        let p = &w.pedestrians()[0];
        assert_eq!(p.position_at(0.0), [5.0, -2.0]);
        assert_eq!(p.position_at(1.0), [5.0, -1.0]);
        assert_eq!(p.position_at(4.0), [5.0, 2.0]);
        assert_eq!(p.position_at(5.0), [5.0, 1.0]);
        assert_eq!(p.position_at(8.0), [5.0, -2.0]);
        // At t = 2 s it stands at y = 0 right in front of a ray along x.
        let h = w.cast(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 2.0).unwrap();
        assert!(close(h.range_m, 4.75) && h.surface.kind == SurfaceKind::Pedestrian);
        assert!(w.cast(&Point3::new(0.0, 0.0, 1.0), &Vector3::x(), 0.0).is_none());
    }

    #[test]
    fn nearest_surface_wins() {
        let w = world(
            "[[box]]\ncenter = [2.0, 0.0]\nsize = [0.2, 0.2, 1.0]\n\
             [[wall]]\nfrom = [3.0, -1.0]\nto = [3.0, 1.0]\nheight_m = 1.0\nthickness_m = 0.1\n",
        );
        let h = w.cast(&Point3::new(0.0, 0.0, 0.5), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 1.9) && h.surface.kind == SurfaceKind::Box);
        let h = w.cast(&Point3::new(0.0, 0.5, 0.5), &Vector3::x(), 0.0).unwrap();
        assert!(close(h.range_m, 2.95) && h.surface.kind == SurfaceKind::Wall);
    }

    #[test]
    fn static_surface_height() {
        let w = world("[[box]]\ncenter = [2.0, 0.0]\nsize = [0.4, 0.4, 0.1]\n");
        assert!(close(w.static_surface_height_m(2.1, 0.1), 0.1));
        assert!(close(w.static_surface_height_m(2.3, 0.1), 0.0));
        assert!(w.near_static_object(2.25, 0.0, 0.06));
        assert!(!w.near_static_object(2.3, 0.0, 0.06));
    }
}
