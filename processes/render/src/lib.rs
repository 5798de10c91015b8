//! tilt3d-render: a map export (docs/interfaces.md "Map export") as a PNG a
//! person can read.
//!
//! The picture: the elevation as a colour map (viridis-like, legend in cm),
//! obstacle memory ≥ 1 in solid [`OBSTACLE_RGB`] on top, unknown cells in a
//! grey checker no elevation colour can be confused with, the robot's path
//! and its current pose, a scale bar in metres and a title with the scenario
//! and the time. World x runs to the right, y up (the map seen from above).
//!
//! The map core is [`render`] on in-memory layers; [`load_export`] reads an
//! export directory and [`render_export_dir`] does both and writes the PNG.

use std::path::{Path, PathBuf};

pub mod font;

/// Obstacle memory ≥ 1 (Eq. 14).
pub const OBSTACLE_RGB: [u8; 3] = [220, 30, 30];
/// Unknown cells: a two-tone grey checker.
pub const UNKNOWN_RGB: [u8; 3] = [196, 196, 196];
pub const UNKNOWN_ALT_RGB: [u8; 3] = [176, 176, 176];
/// The dead-reckoned path (what the robot believed) and the true path.
pub const PATH_RGB: [u8; 3] = [255, 0, 255];
pub const TRUE_PATH_RGB: [u8; 3] = [0, 200, 255];
/// The robot's current pose marker.
pub const ROBOT_RGB: [u8; 3] = [0, 0, 0];
const ROBOT_OUTLINE_RGB: [u8; 3] = [250, 250, 250];
const BACKGROUND_RGB: [u8; 3] = [255, 255, 255];
const INK_RGB: [u8; 3] = [20, 20, 20];

/// Viridis-like stops, low to high: no red and no grey, so obstacles and
/// unknown cells stay distinct from every height.
const COLORMAP: [[u8; 3]; 5] = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    #[error("cannot write {path}: {message}")]
    Write { path: PathBuf, message: String },
}

/// The layers of a map export: row a is cell m = m0 + a (along x), column b
/// is cell n = n0 + b (along y).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapLayers {
    pub rows: usize,
    pub cols: usize,
    pub m0: i64,
    pub n0: i64,
    pub cell_m: f64,
    /// Row-major (rows × cols), metres, NaN = unknown.
    pub elevation_m: Vec<f32>,
    /// Row-major (rows × cols): −1 unknown, 0 free, 1..9 obstacle memory.
    pub obstacle: Vec<i8>,
}

impl From<&tilt3d_mapper::MapExport> for MapLayers {
    fn from(e: &tilt3d_mapper::MapExport) -> Self {
        Self {
            rows: e.rows,
            cols: e.cols,
            m0: e.meta.m0,
            n0: e.meta.n0,
            cell_m: e.meta.cell_m,
            elevation_m: e.elevation_m.clone(),
            obstacle: e.obstacle.clone(),
        }
    }
}

/// A map export directory read for rendering: the map, and what the
/// directory says about the run. Optional files: `robot_path.npy` and
/// `truth_path.npy` (float32 (K, 3): x_m, y_m, heading_deg, written by the
/// simulator), `metrics.json` (its `scenario` and `duration_s` name the run).
pub fn load_export(dir: &Path) -> Result<(MapLayers, Overlay), RenderError> {
    let export = tilt3d_mapper::read_map_export(dir)
        .map_err(|e| RenderError::Read { path: dir.to_path_buf(), message: e.to_string() })?;
    let read_path = |name: &str| -> Result<Vec<[f64; 2]>, RenderError> {
        let p = dir.join(name);
        if !p.exists() {
            return Ok(Vec::new());
        }
        let a = tilt3d_mapper::npy::read::<f32>(&p)
            .map_err(|e| RenderError::Read { path: p.clone(), message: e.to_string() })?;
        if a.shape.len() != 2 || a.shape[1] < 2 {
            return Err(RenderError::Format { path: p, message: format!("shape {:?} is not (K, 3)", a.shape) });
        }
        a.data
            .chunks(a.shape[1])
            .enumerate()
            .map(|(i, r)| {
                let (x, y) = (f64::from(r[0]), f64::from(r[1]));
                tilt3d_config::limits::check_world_xy(&format!("row {i}"), x, y)
                    .map(|()| [x, y])
                    .map_err(|e| RenderError::Format { path: p.clone(), message: e.to_string() })
            })
            .collect()
    };
    let mut overlay = Overlay {
        title: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        time_s: None,
        robot: Some(export.meta.robot),
        path: read_path("robot_path.npy")?,
        true_path: read_path("truth_path.npy")?,
    };
    let metrics = dir.join("metrics.json");
    if let Ok(text) = std::fs::read_to_string(&metrics) {
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| RenderError::Format { path: metrics.clone(), message: e.to_string() })?;
        if let Some(name) = v.get("scenario").and_then(|s| s.as_str()) {
            overlay.title = name.to_string();
        }
        overlay.time_s = v.get("duration_s").and_then(|t| t.as_f64());
    }
    Ok((MapLayers::from(&export), overlay))
}

/// Renders an export directory to `png` (title overridden by `title`).
pub fn render_export_dir(dir: &Path, png: &Path, title: Option<&str>) -> Result<Layout, RenderError> {
    let (map, mut overlay) = load_export(dir)?;
    if let Some(t) = title {
        overlay.title = t.to_string();
    }
    let (img, layout) = render(&map, &overlay);
    img.write_png(png)?;
    Ok(layout)
}

/// What is drawn on top of the map.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Overlay {
    /// Usually the scenario name.
    pub title: String,
    /// Time of the map, seconds (shown in the title).
    pub time_s: Option<f64>,
    /// Current pose x_m, y_m, heading_deg.
    pub robot: Option<[f64; 3]>,
    /// The path the robot believed it drove (x_m, y_m).
    pub path: Vec<[f64; 2]>,
    /// The true path, if known (simulation).
    pub true_path: Vec<[f64; 2]>,
}

/// An RGB image, 8 bits per channel, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Image {
    pub fn new(width: usize, height: usize, fill: [u8; 3]) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&fill);
        }
        Self { width, height, rgb }
    }

    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = (y * self.width + x) * 3;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    pub fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fills the part of the rectangle that lies in the image (whatever
    /// its size: the loop runs over the image, never over the rectangle).
    fn fill_rect(&mut self, x: i64, y: i64, w: i64, h: i64, c: [u8; 3]) {
        let (x0, y0) = (x.max(0), y.max(0));
        let x1 = x.saturating_add(w).min(self.width as i64);
        let y1 = y.saturating_add(h).min(self.height as i64);
        for yy in y0..y1 {
            for xx in x0..x1 {
                self.put(xx, yy, c);
            }
        }
    }

    fn text(&mut self, s: &str, x: i64, y: i64, scale: usize, c: [u8; 3]) {
        font::for_each_pixel(s, x, y, scale, |px, py| self.put(px, py, c));
    }

    /// A line `thick` pixels wide (square brush), clipped to the image
    /// first, so its cost is bounded by the image whatever its ends.
    fn line(&mut self, a: (f64, f64), b: (f64, f64), thick: i64, c: [u8; 3]) {
        let margin = thick as f64;
        let bounds = (-margin, -margin, self.width as f64 + margin, self.height as f64 + margin);
        let Some((a, b)) = clip_segment(a, b, bounds) else { return };
        let steps = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let f = k as f64 / steps as f64;
            let (x, y) = (a.0 + f * (b.0 - a.0), a.1 + f * (b.1 - a.1));
            let (x, y) = (x.round() as i64, y.round() as i64);
            self.fill_rect(x - thick / 2, y - thick / 2, thick, thick, c);
        }
    }

    /// Encodes the image as PNG.
    pub fn encode_png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.rgb)?;
        }
        Ok(out)
    }

    /// Writes the image as a PNG file.
    pub fn write_png(&self, path: &Path) -> Result<(), RenderError> {
        let err = |e: String| RenderError::Write { path: path.to_path_buf(), message: e };
        let bytes = self.encode_png().map_err(|e| err(e.to_string()))?;
        tilt3d_files::write_atomic(path, &bytes).map_err(|e| err(e.to_string()))
    }
}

/// Decodes an 8-bit RGB or RGBA PNG (for tests and tools).
pub fn decode_png(bytes: &[u8]) -> Result<Image, String> {
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().map_err(|e| e.to_string())?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => return Err(format!("unsupported PNG colour type {other:?}")),
    };
    if info.bit_depth != png::BitDepth::Eight {
        return Err(format!("unsupported PNG bit depth {:?}", info.bit_depth));
    }
    let (w, h) = (info.width as usize, info.height as usize);
    let mut rgb = Vec::with_capacity(w * h * 3);
    for px in buf[..w * h * channels].chunks(channels) {
        rgb.extend_from_slice(&px[..3]);
    }
    Ok(Image { width: w, height: h, rgb })
}

/// The colour of a height in [lo, hi] (clamped).
pub fn elevation_rgb(z_m: f64, lo_m: f64, hi_m: f64) -> [u8; 3] {
    let f = if hi_m > lo_m { ((z_m - lo_m) / (hi_m - lo_m)).clamp(0.0, 1.0) } else { 0.5 };
    let pos = f * (COLORMAP.len() - 1) as f64;
    let k = (pos.floor() as usize).min(COLORMAP.len() - 2);
    let t = pos - k as f64;
    let (a, b) = (COLORMAP[k], COLORMAP[k + 1]);
    [0, 1, 2].map(|i| (f64::from(a[i]) + t * (f64::from(b[i]) - f64::from(a[i]))).round() as u8)
}

/// Where the map and its decorations sit in the picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// Pixels per cell.
    pub cell_px: usize,
    /// Top-left pixel of the map area.
    pub map_x: usize,
    pub map_y: usize,
    pub rows: usize,
    pub cols: usize,
    pub m0: i64,
    pub n0: i64,
    pub cell_m: f64,
}

impl Layout {
    /// The top-left pixel of grid cell (m, n), if it is on the map.
    pub fn cell_to_pixel(&self, m: i64, n: i64) -> Option<(usize, usize)> {
        let a = m - self.m0;
        let b = n - self.n0;
        if a < 0 || b < 0 || a as usize >= self.rows || b as usize >= self.cols {
            return None;
        }
        let x = self.map_x + a as usize * self.cell_px;
        let y = self.map_y + (self.cols - 1 - b as usize) * self.cell_px;
        Some((x, y))
    }

    /// The pixel of world point (x, y), fractional.
    pub fn world_to_pixel(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let s = self.cell_px as f64;
        let a = x_m / self.cell_m - self.m0 as f64;
        let b = y_m / self.cell_m - self.n0 as f64;
        (self.map_x as f64 + a * s, self.map_y as f64 + (self.cols as f64 - b) * s)
    }
}

/// Largest side of the map area, pixels.
const MAP_TARGET_PX: usize = 1100;
const MARGIN: usize = 12;
const TITLE_SCALE: usize = 2;
const LABEL_SCALE: usize = 2;
const LEGEND_W: usize = 190;

/// A "nice" step (1, 2 or 5 × 10ᵏ) at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let mag = 10f64.powf(raw.max(1e-9).log10().floor());
    for f in [1.0, 2.0, 5.0, 10.0] {
        if f * mag >= raw {
            return f * mag;
        }
    }
    10.0 * mag
}

/// Renders the map with its overlay.
pub fn render(map: &MapLayers, overlay: &Overlay) -> (Image, Layout) {
    let rows = map.rows.max(1);
    let cols = map.cols.max(1);
    let cell_px = (MAP_TARGET_PX / rows.max(cols)).clamp(1, 8);
    let title_h = font::GLYPH_H * TITLE_SCALE + MARGIN;
    let map_w = rows * cell_px;
    let map_h = cols * cell_px;
    let bottom_h = font::GLYPH_H * LABEL_SCALE + 24;
    let width = MARGIN + map_w + MARGIN + LEGEND_W;
    let legend_min_h = 420;
    let height = MARGIN + title_h + map_h.max(legend_min_h) + bottom_h + MARGIN;
    let layout = Layout {
        cell_px,
        map_x: MARGIN,
        map_y: MARGIN + title_h,
        rows,
        cols,
        m0: map.m0,
        n0: map.n0,
        cell_m: map.cell_m,
    };
    let mut img = Image::new(width, height, BACKGROUND_RGB);

    // Height range: from the 1st percentile of the known cells (a few noisy
    // cells far out must not squash the floor's colours) to the highest
    // (obstacles are what matters), widened to whole legend steps.
    let mut known: Vec<f64> = map.elevation_m.iter().filter(|z| z.is_finite()).map(|&z| f64::from(z)).collect();
    known.sort_by(f64::total_cmp);
    let (lo, hi) = match (known.get(known.len() / 100), known.last()) {
        (Some(&l), Some(&h)) => (l, h),
        _ => (f64::INFINITY, f64::NEG_INFINITY),
    };
    let (lo_cm, hi_cm) = if lo.is_finite() { (lo * 100.0, hi * 100.0) } else { (0.0, 10.0) };
    let step_cm = nice_step(((hi_cm - lo_cm) / 5.0).max(1.0));
    let lo_cm = (lo_cm / step_cm).floor() * step_cm;
    let hi_cm = ((hi_cm / step_cm).ceil() * step_cm).max(lo_cm + step_cm);
    let (lo_m, hi_m) = (lo_cm / 100.0, hi_cm / 100.0);

    // Cells.
    for a in 0..map.rows {
        for b in 0..map.cols {
            let i = a * map.cols + b;
            let z = map.elevation_m.get(i).copied().unwrap_or(f32::NAN);
            let obstacle = map.obstacle.get(i).copied().unwrap_or(-1);
            let Some((x, y)) = layout.cell_to_pixel(map.m0 + a as i64, map.n0 + b as i64) else { continue };
            let s = cell_px as i64;
            if obstacle >= 1 {
                img.fill_rect(x as i64, y as i64, s, s, OBSTACLE_RGB);
            } else if z.is_finite() {
                img.fill_rect(x as i64, y as i64, s, s, elevation_rgb(f64::from(z), lo_m, hi_m));
            } else {
                for yy in 0..s {
                    for xx in 0..s {
                        let (px, py) = (x as i64 + xx, y as i64 + yy);
                        let alt = ((px / 4) + (py / 4)) % 2 == 0;
                        img.put(px, py, if alt { UNKNOWN_ALT_RGB } else { UNKNOWN_RGB });
                    }
                }
            }
        }
    }
    // Frame.
    let (fx, fy, fw, fh) = (layout.map_x as i64 - 1, layout.map_y as i64 - 1, map_w as i64 + 2, map_h as i64 + 2);
    img.fill_rect(fx, fy, fw, 1, INK_RGB);
    img.fill_rect(fx, fy + fh - 1, fw, 1, INK_RGB);
    img.fill_rect(fx, fy, 1, fh, INK_RGB);
    img.fill_rect(fx + fw - 1, fy, 1, fh, INK_RGB);

    // Paths and pose, drawn on a layer clipped to the map area.
    let mut layer = Image::new(width, height, BACKGROUND_RGB);
    for (path, colour) in [(&overlay.true_path, TRUE_PATH_RGB), (&overlay.path, PATH_RGB)] {
        for w in path.windows(2) {
            layer.line(layout.world_to_pixel(w[0][0], w[0][1]), layout.world_to_pixel(w[1][0], w[1][1]), 2, colour);
        }
    }
    if let Some([x, y, heading]) = overlay.robot {
        draw_robot(&mut layer, &layout, x, y, heading);
    }
    for yy in layout.map_y..layout.map_y + map_h {
        for xx in layout.map_x..layout.map_x + map_w {
            let i = yy * width + xx;
            if layer.rgb[i * 3..i * 3 + 3] != BACKGROUND_RGB {
                img.rgb[i * 3..i * 3 + 3].copy_from_slice(&layer.rgb[i * 3..i * 3 + 3]);
            }
        }
    }

    // Title.
    let mut title = overlay.title.clone();
    if let Some(t) = overlay.time_s {
        title.push_str(&format!("   T = {t:.1} S"));
    }
    img.text(&title, MARGIN as i64, MARGIN as i64, TITLE_SCALE, INK_RGB);

    // Scale bar under the map: a nice length near a fifth of the map width.
    let map_width_m = rows as f64 * map.cell_m;
    let bar_m = nice_step((map_width_m / 5.0).max(map.cell_m));
    let bar_px = (bar_m / map.cell_m * cell_px as f64).round() as i64;
    let bar_y = (layout.map_y + map_h.max(legend_min_h) + 10) as i64;
    img.fill_rect(MARGIN as i64, bar_y, bar_px, 4, INK_RGB);
    img.fill_rect(MARGIN as i64, bar_y - 4, 2, 12, INK_RGB);
    img.fill_rect(MARGIN as i64 + bar_px - 2, bar_y - 4, 2, 12, INK_RGB);
    let label = if bar_m >= 1.0 { format!("{bar_m:.0} M") } else { format!("{:.0} CM", bar_m * 100.0) };
    img.text(&label, MARGIN as i64 + bar_px + 8, bar_y - 5, LABEL_SCALE, INK_RGB);

    // Legend: colour bar with ticks in cm, then the swatches.
    let lx = (MARGIN + map_w + MARGIN + 8) as i64;
    let ly = layout.map_y as i64;
    img.text("HEIGHT CM", lx, ly, LABEL_SCALE, INK_RGB);
    let bar_top = ly + 26;
    let bar_h = 200i64;
    for k in 0..bar_h {
        let z = hi_m - (hi_m - lo_m) * k as f64 / (bar_h - 1) as f64;
        img.fill_rect(lx, bar_top + k, 24, 1, elevation_rgb(z, lo_m, hi_m));
    }
    let ticks = ((hi_cm - lo_cm) / step_cm).round() as i64;
    for t in 0..=ticks {
        let v = lo_cm + t as f64 * step_cm;
        let y = bar_top + bar_h - 1 - ((bar_h - 1) as f64 * t as f64 / ticks.max(1) as f64).round() as i64;
        img.fill_rect(lx + 24, y, 6, 1, INK_RGB);
        img.text(&format!("{v:.0}"), lx + 34, y - 7, LABEL_SCALE, INK_RGB);
    }
    let mut sy = bar_top + bar_h + 20;
    let swatch = |img: &mut Image, y: i64, c: [u8; 3], alt: Option<[u8; 3]>, name: &str| {
        img.fill_rect(lx, y, 24, 16, c);
        if let Some(a) = alt {
            img.fill_rect(lx, y, 12, 8, a);
            img.fill_rect(lx + 12, y + 8, 12, 8, a);
        }
        img.text(name, lx + 32, y + 1, LABEL_SCALE, INK_RGB);
    };
    swatch(&mut img, sy, OBSTACLE_RGB, None, "OBSTACLE");
    sy += 26;
    swatch(&mut img, sy, UNKNOWN_RGB, Some(UNKNOWN_ALT_RGB), "UNKNOWN");
    sy += 26;
    if !overlay.path.is_empty() {
        swatch(&mut img, sy, PATH_RGB, None, "PATH");
        sy += 26;
    }
    if !overlay.true_path.is_empty() {
        swatch(&mut img, sy, TRUE_PATH_RGB, None, "TRUE PATH");
        sy += 26;
    }
    if overlay.robot.is_some() {
        swatch(&mut img, sy, ROBOT_RGB, None, "ROBOT");
    }
    (img, layout)
}

/// The part of segment a–b inside the box (x0, y0, x1, y1) (Liang–Barsky);
/// `None` when none is, or an end is not finite.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (x0, y0, x1, y1): (f64, f64, f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0 - x0), (dx, x1 - a.0), (-dy, a.1 - y0), (dy, y1 - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some(((a.0 + t0 * dx, a.1 + t0 * dy), (a.0 + t1 * dx, a.1 + t1 * dy)))
}

/// A filled triangle 0.4 m long pointing along the heading.
fn draw_robot(img: &mut Image, layout: &Layout, x: f64, y: f64, heading_deg: f64) {
    let (s, c) = heading_deg.to_radians().sin_cos();
    let len = 0.4;
    let half_w = 0.15;
    let tip = layout.world_to_pixel(x + c * len * 0.6, y + s * len * 0.6);
    let left = layout.world_to_pixel(x - c * len * 0.4 - s * half_w, y - s * len * 0.4 + c * half_w);
    let right = layout.world_to_pixel(x - c * len * 0.4 + s * half_w, y - s * len * 0.4 - c * half_w);
    let pts = [tip, left, right];
    let (x0, x1) = (
        pts.iter().map(|p| p.0).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max),
    );
    let (y0, y1) = (
        pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min),
        pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max),
    );
    let edge = |a: (f64, f64), b: (f64, f64), p: (f64, f64)| (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
    if ![x0, x1, y0, y1].iter().all(|v| v.is_finite()) {
        return;
    }
    // Only the pixels of the image are visited, however large the triangle.
    let (x0, x1) = (x0.floor().max(0.0) as i64, x1.ceil().min(img.width as f64) as i64);
    let (y0, y1) = (y0.floor().max(0.0) as i64, y1.ceil().min(img.height as f64) as i64);
    for py in y0..=y1 {
        for px in x0..=x1 {
            let p = (px as f64 + 0.5, py as f64 + 0.5);
            let (e0, e1, e2) = (edge(tip, left, p), edge(left, right, p), edge(right, tip, p));
            if (e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0) || (e0 <= 0.0 && e1 <= 0.0 && e2 <= 0.0) {
                img.put(px, py, ROBOT_RGB);
            }
        }
    }
    for (a, b) in [(tip, left), (left, right), (right, tip)] {
        img.line(a, b, 1, ROBOT_OUTLINE_RGB);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_map() -> MapLayers {
        let (rows, cols) = (40, 30);
        let mut elevation_m = vec![f32::NAN; rows * cols];
        let mut obstacle = vec![-1i8; rows * cols];
        for a in 0..rows {
            for b in 0..cols / 2 {
                elevation_m[a * cols + b] = 0.01 * a as f32;
                obstacle[a * cols + b] = 0;
            }
        }
        obstacle[10 * cols + 5] = 4;
        MapLayers { rows, cols, m0: -5, n0: 3, cell_m: 0.03, elevation_m, obstacle }
    }

    #[test]
    fn obstacle_unknown_and_heights_have_their_colours_after_a_png_round_trip() {
        let map = small_map();
        let overlay = Overlay { title: "test".into(), time_s: Some(1.5), ..Default::default() };
        let (img, layout) = render(&map, &overlay);
        let png = decode_png(&img.encode_png().unwrap()).unwrap();
        assert_eq!((png.width, png.height), (img.width, img.height));
        let centre = |m: i64, n: i64| {
            let (x, y) = layout.cell_to_pixel(m, n).unwrap();
            png.pixel(x + layout.cell_px / 2, y + layout.cell_px / 2).unwrap()
        };
        // Row a = 10, column b = 5 is cell (m0 + 10, n0 + 5).
        assert_eq!(centre(5, 8), OBSTACLE_RGB);
        // Its neighbour is free: an elevation colour, neither red nor grey.
        let free = centre(6, 8);
        assert_ne!(free, OBSTACLE_RGB);
        assert!(COLORMAP.iter().any(|c| c.iter().zip(free).all(|(a, b)| (i32::from(*a) - i32::from(b)).abs() < 90)));
        // The upper half of the columns is unknown.
        let u = centre(0, 3 + 25);
        assert!(u == UNKNOWN_RGB || u == UNKNOWN_ALT_RGB, "{u:?}");
        // Higher cells are brighter along the colour map (a = 0 → 39).
        let low = centre(-5, 3);
        let high = centre(-5 + 39, 3);
        let lum = |c: [u8; 3]| u32::from(c[0]) + u32::from(c[1]) + u32::from(c[2]);
        assert!(lum(high) > lum(low), "{low:?} {high:?}");
    }

    #[test]
    fn y_grows_upwards_and_x_to_the_right() {
        let map = small_map();
        let (_, l) = render(&map, &Overlay::default());
        let (x0, y0) = l.cell_to_pixel(0, 10).unwrap();
        let (x1, y1) = l.cell_to_pixel(1, 11).unwrap();
        assert!(x1 > x0 && y1 < y0);
        assert!(l.cell_to_pixel(-6, 10).is_none());
        let (px, py) = l.world_to_pixel(0.0, 0.3);
        assert_eq!(
            (px.round() as usize, py.round() as usize),
            (l.cell_to_pixel(0, 10).unwrap().0, l.cell_to_pixel(0, 10).unwrap().1 + l.cell_px)
        );
    }

    #[test]
    fn robot_marker_is_drawn_at_its_pose() {
        let map = small_map();
        let overlay =
            Overlay { robot: Some([0.0, 0.5, 0.0]), path: vec![[-0.1, 0.5], [0.0, 0.5]], ..Default::default() };
        let (img, l) = render(&map, &overlay);
        let (x, y) = l.world_to_pixel(0.0, 0.5);
        assert_eq!(img.pixel(x as usize + 2, y as usize), Some(ROBOT_RGB));
    }

    #[test]
    fn lines_and_shapes_with_extreme_ends_cost_no_more_than_the_image() {
        // Each of these looped for hours (or forever) before: the work is
        // now bounded by the image's pixels.
        let mut img = Image::new(64, 48, [0, 0, 0]);
        let t = std::time::Instant::now();
        img.line((10.0, 10.0), (f64::INFINITY, 5.0), 2, [255, 0, 0]);
        img.line((10.0, 10.0), (1e30, -1e30), 2, [255, 0, 0]);
        img.line((f64::NAN, 0.0), (3.0, 3.0), 2, [255, 0, 0]);
        img.fill_rect(0, 0, i64::MAX, i64::MAX, [0, 255, 0]);
        img.fill_rect(i64::MAX - 1, 5, i64::MAX, 2, [0, 255, 0]);
        let layout = render(&small_map(), &Overlay::default()).1;
        draw_robot(&mut img, &layout, 1e30, -1e30, 0.0);
        let huge = MapLayers { cell_m: 1e-12, ..small_map() };
        let (big, _) = render(&huge, &Overlay { robot: Some([0.0, 0.0, 0.0]), ..Overlay::default() });
        assert!(big.width > 0);
        assert!(t.elapsed() < std::time::Duration::from_secs(5), "bounded work: {:?}", t.elapsed());
        // A segment crossing the image is still drawn where it lies inside.
        let mut img = Image::new(64, 48, [0, 0, 0]);
        img.line((-1e9, 20.0), (1e9, 20.0), 1, [9, 9, 9]);
        assert_eq!(img.pixel(32, 20), Some([9, 9, 9]));
    }

    #[test]
    fn an_export_with_unphysical_metadata_or_path_is_refused_naming_it() {
        let d = tempfile::tempdir().unwrap();
        let write = |cell_m: f64, path: &[f32]| {
            let meta = serde_json::json!({
                "m0": 0, "n0": 0, "cell_m": cell_m, "height_step_m": 0.02, "frame": "world",
                "stamp_ns": 0, "robot": [0.0, 0.0, 0.0]
            });
            std::fs::write(d.path().join("meta.json"), meta.to_string()).unwrap();
            tilt3d_mapper::npy::write(&d.path().join("elevation.npy"), &[2, 2], &[0.0f32; 4]).unwrap();
            tilt3d_mapper::npy::write(&d.path().join("obstacle.npy"), &[2, 2], &[0i8; 4]).unwrap();
            tilt3d_mapper::npy::write(&d.path().join("robot_path.npy"), &[path.len() / 3, 3], path).unwrap();
        };
        write(0.03, &[0.0, 0.0, 0.0, 1.0, 1.0, 0.0]);
        assert!(load_export(d.path()).is_ok(), "the well-formed export reads");
        for cell_m in [0.0, 1e-12, -0.03] {
            write(cell_m, &[0.0, 0.0, 0.0]);
            let e = load_export(d.path()).unwrap_err().to_string();
            assert!(e.contains("cell_m"), "{cell_m}: {e}");
        }
        for bad in [f32::INFINITY, 1e30] {
            write(0.03, &[0.0, 0.0, 0.0, bad, 0.0, 0.0]);
            let e = load_export(d.path()).unwrap_err().to_string();
            assert!(e.contains("robot_path.npy") && e.contains("row 1"), "{bad}: {e}");
        }
    }

    #[test]
    fn colour_map_ends() {
        assert_eq!(elevation_rgb(0.0, 0.0, 1.0), COLORMAP[0]);
        assert_eq!(elevation_rgb(2.0, 0.0, 1.0), COLORMAP[4]);
        assert_eq!(nice_step(0.3), 0.5);
        assert_eq!(nice_step(1.2), 2.0);
        assert_eq!(nice_step(7.0), 10.0);
    }
}
