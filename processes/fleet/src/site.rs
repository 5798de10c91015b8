//! Each robot's map frame in the site frame: a planar rigid transform, the
//! same planar model as the robot's own world frame (docs/system.md §4,
//! Eq. 6 about z only).

/// Where a robot's map frame lies in the site: its origin at (`x_m`, `y_m`)
/// and its x axis `heading_deg` counter-clockwise from the site's x axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiteTransform {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
    cos: f64,
    sin: f64,
}

impl SiteTransform {
    pub fn new(x_m: f64, y_m: f64, heading_deg: f64) -> Self {
        let r = heading_deg.to_radians();
        Self { x_m, y_m, heading_deg, cos: r.cos(), sin: r.sin() }
    }

    pub fn identity() -> Self {
        Self::new(0.0, 0.0, 0.0)
    }

    /// A point of the robot's map frame in the site frame.
    pub fn to_site(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (c, s) = (self.cos, self.sin);
        (self.x_m + c * x_m - s * y_m, self.y_m + s * x_m + c * y_m)
    }

    /// A point of the site frame in the robot's map frame (the inverse).
    pub fn to_robot(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let (c, s) = (self.cos, self.sin);
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// A heading of the robot's frame in the site frame, degrees.
    pub fn heading_to_site(&self, heading_deg: f64) -> f64 {
        (heading_deg + self.heading_deg + 180.0).rem_euclid(360.0) - 180.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_quarter_turn_and_an_offset_map_axes_as_drawn() {
        let t = SiteTransform::new(30.0, 5.0, 90.0);
        // The robot's x axis points along the site's y axis.
        let (x, y) = t.to_site(2.0, 0.0);
        assert!((x - 30.0).abs() < 1e-12 && (y - 7.0).abs() < 1e-12, "{x} {y}");
        let (x, y) = t.to_site(0.0, 1.0);
        assert!((x - 29.0).abs() < 1e-12 && (y - 5.0).abs() < 1e-12, "{x} {y}");
        assert!((t.heading_to_site(100.0) - (-170.0)).abs() < 1e-12);
    }

    #[test]
    fn to_robot_inverts_to_site() {
        let t = SiteTransform::new(-12.5, 40.0, -37.0);
        for (x, y) in [(0.0, 0.0), (3.2, -1.1), (-50.0, 20.0)] {
            let (sx, sy) = t.to_site(x, y);
            let (rx, ry) = t.to_robot(sx, sy);
            assert!((rx - x).abs() < 1e-9 && (ry - y).abs() < 1e-9);
        }
    }
}
