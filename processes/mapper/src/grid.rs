//! The sparse elevation grid (docs/system.md §5, Eq. 8) with its per-scan update:
//! cell heights → median → Gaussian smoothing and hole filling (Eq. 12) →
//! gradient (Eq. 13) → obstacle memory (Eq. 14).
//!
//! **Indexing (Eq. 8).** m = ⌊x / cell⌋, n = ⌊y / cell⌋ with floor, not the
//! original's truncation (which makes the cells at the axes twice as wide):
//! x = −0.01 m is cell −1. Heights quantise as ⌊z / step⌋ (2 cm steps) for
//! the map's representation; the unquantised height is kept too, and
//! flatness is judged on it (docs/system.md §9). Unknown is a distinct state
//! (NaN inside, [`ELEVATION_UNKNOWN`](tilt3d_shared_types::ELEVATION_UNKNOWN)
//! / NaN / −1 outside), never height 0.
//!
//! **Storage.** Square chunks of `chunk_cells`² cells (a power of two, so the
//! chunk of a cell is an arithmetic shift, correct for negatives), allocated
//! when a point or a smoothing sum first lands in them: memory grows with the
//! explored area. Chunks live in an arena indexed by a hash map of chunk
//! coordinates, fronted by a small direct-mapped cache that also remembers
//! chunks that do not exist; a scan touches a few chunks, so its cost does
//! not depend on how many exist. The per-scan work lists carry each cell's
//! arena and local index, so a cell is looked up once per scan.
//!
//! **How points combine in a cell.** Within one scan the points falling in a
//! cell form one observation: their mean if they spread by at most
//! `replace_threshold_m` (one surface: averaging removes noise), else their
//! maximum (a vertical face or an edge inside the cell: an elevation map
//! keeps the top). Across scans the cell height is a running mean of
//! consistent observations (count capped at `max_averaged_observations`,
//! so it keeps tracking); an observation more than `replace_threshold_m`
//! *above* the estimate replaces it at once (something now stands there).
//!
//! **Lowering needs free-space evidence.** A point more than
//! `replace_threshold_m` *below* the estimate is no proof that the top is
//! gone: the base of a wall and the floor right at it land in the wall's
//! cell, and a nodding or moving scan line hits one face at every height in
//! turn, so "the newest observation wins" would leave a wall cell at
//! whatever height the line crossed last and Eq. 14 would forget it. Such a
//! point is kept aside as the cell's *pending* lower height (the highest
//! one since the estimate was set; on a raise the old estimate) and the
//! estimate is only lowered to it when a beam's ray passes through the
//! cell's column more than `free_space_tolerance_m` below the estimate and
//! ends beyond the cell: nothing that tall stands there any more. Each ray
//! is sampled at `free_space_cells` points one cell apart along it, before
//! its last `free_space_margin_m` (range noise can put a point behind the surface it
//! hit, so the end of a ray proves nothing) — a bounded cost per beam, and
//! only rays ending within reach of a pending height are walked at all
//! (per-chunk masks of 16 × 16 blocks, [`HOT_EPOCH_SCANS`]). That
//! is how a moving obstacle that left a cell stops occupying it: the floor
//! seen there is pending, the rays that reach the floor beyond it cross the
//! cell low, the floor height replaces the obstacle's, the gradient drops
//! and Eq. 14 resets the obstacle memory to 0 in that scan. A wall's cells
//! are never crossed below their top (the wall stops every ray that would),
//! so they keep the top of the face seen.
//!
//! **Which cells a scan recomputes.** Cells whose height changed (touched),
//! their median window, the Gaussian window of every changed median (the
//! sums are incremental, see [`crate::smoothing`]). The Eq. 13 gradient is
//! stored per cell and refreshed within one cell of every smoothed height
//! that may have changed (under `BlindAreaPolicy::Zero` also along the
//! border of a new chunk), so Eq. 14 and the front strip read it instead
//! of recomputing it. The obstacle memory is updated on every cell whose
//! smoothed height was recomputed, and on touched cells below ε: that is
//! this scan's observation of those cells (Eq. 14).

use std::cell::Cell;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use tilt3d_config::{BlindAreaPolicy, FlatnessConfig, GridConfig, SmoothingConfig};

use crate::obstacle_memory::obstacle_update;
use crate::smoothing::{GaussianKernel, MAX_MEDIAN_WINDOW, median_of};

/// Eq. 8 with floor: the index of coordinate `v_m` in cells of `cell_m`.
/// `None` when the result does not fit (non-finite or absurdly far).
pub fn cell_index(v_m: f64, cell_m: f64) -> Option<i32> {
    let q = v_m / cell_m;
    // |q| < 2³⁰ fits i32 with room for windows.
    if q.is_nan() || q.abs() >= f64::from(1i32 << 30) {
        return None;
    }
    // floor by truncation (the baseline x86-64 target has no SSE4.1 round,
    // so f64::floor is a libm call on the per-beam path).
    let t = q as i32;
    Some(if f64::from(t) > q { t - 1 } else { t })
}

/// [`cell_index`] with a multiply by `inv_cell_m` = 1 / `cell_m` instead of
/// the division, the same index: the product differs from the correctly
/// rounded quotient by a few ulps, so both floor to the same integer unless
/// they lie that close to one; then (and for large or non-finite values)
/// the division decides.
#[inline]
pub fn cell_index_fast(v_m: f64, cell_m: f64, inv_cell_m: f64) -> Option<i32> {
    let q = v_m * inv_cell_m;
    // The reciprocal and the product each round once, the quotient once: the
    // two differ by < 3·2⁻⁵³·|q|, below 2⁻²³ < 1e-6 for |q| < 2²⁹.
    if q.abs() < f64::from(1i32 << 29) {
        let t = q as i32;
        let f = if f64::from(t) > q { t - 1 } else { t };
        // Exact: q and f are within 1 of each other and ulp(q) ≤ 1.
        let frac = q - f64::from(f);
        if frac > 1e-6 && frac < 1.0 - 1e-6 {
            return Some(f);
        }
    }
    cell_index_cold(v_m, cell_m)
}

/// [`cell_index`] for a sequence of nearby coordinates (along a row of the
/// front strip, one cell apart): the index is looked for next to the
/// previous one, which costs compares instead of a float → int conversion.
/// Same index, by the margin argument of [`cell_index_fast`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct IndexTracker {
    index: i32,
    /// `index` as f64 (exact).
    index_f: f64,
}

impl IndexTracker {
    pub(crate) fn new() -> Self {
        Self { index: 0, index_f: 0.0 }
    }

    #[inline]
    pub(crate) fn index(&mut self, v_m: f64, cell_m: f64, inv_cell_m: f64) -> Option<i32> {
        let q = v_m * inv_cell_m;
        let k = self.index + i32::from(q >= self.index_f + 1.0) - i32::from(q < self.index_f);
        let k_f = f64::from(k);
        let frac = q - k_f;
        if q.abs() < f64::from(1i32 << 29) && frac > 1e-6 && frac < 1.0 - 1e-6 {
            self.index = k;
            self.index_f = k_f;
            return Some(k);
        }
        let k = cell_index_fast(v_m, cell_m, inv_cell_m)?;
        self.index = k;
        self.index_f = f64::from(k);
        Some(k)
    }
}

#[cold]
#[inline(never)]
fn cell_index_cold(v_m: f64, cell_m: f64) -> Option<i32> {
    cell_index(v_m, cell_m)
}

/// The 8 directions of Eq. 13's neighbourhood.
const DIRECTIONS: [(i32, i32); 8] = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)];

/// A step spread over two cells: the cell between lies between the two, and
/// the smaller part of the step is at least this share of the larger. A lone
/// raised cell that the Gaussian (Eq. 12) smears a few percent into its
/// neighbours is no such step; a 5 cm step whose middle cell lies anywhere
/// from 1 to 4 cm is (outside that range one half alone exceeds 4 cm).
const SPLIT_STEP_RATIO: f32 = 0.25;

/// The height of a step spread over two cells from its two parts (the
/// differences across each cell boundary, in order), or NaN when the parts
/// are no such step ([`SPLIT_STEP_RATIO`]; NaN parts fail every comparison).
#[inline(always)]
fn split_step(first: f32, second: f32) -> f32 {
    let (small, large) = if first.abs() < second.abs() { (first, second) } else { (second, first) };
    if small * large > 0.0 && small.abs() >= SPLIT_STEP_RATIO * large.abs() { (first + second).abs() } else { f32::NAN }
}

/// Eq. 13 at one cell: the largest |difference| between its height and a
/// known neighbour's; with `span` 2 also the whole of a step spread over two
/// cells ([`SPLIT_STEP_RATIO`], `FlatnessConfig::gradient_span_cells`) that
/// this cell is at the foot of or in the middle of, where the cells within
/// two of it in the 8 directions differ by more than `threshold_m` (a split
/// step that small would mark nothing, and most cells, on open floor, stop
/// at that test). `at(di, dj)` reads the smoothed height of the cell
/// (di, dj) away: `None` outside every chunk, NaN unknown (read as 0 under
/// `ZERO_BLIND`). `None` when the centre or every neighbour is unknown. The
/// maxima are plain compare-selects from −1: a NaN difference never compares
/// greater, and the differences are ≥ +0.
#[inline(always)]
fn step_gradient<const ZERO_BLIND: bool>(
    span: i32,
    threshold_m: f32,
    at: impl Fn(i32, i32) -> Option<f32>,
) -> Option<f32> {
    let read = |v: Option<f32>| match v {
        None => f32::NAN,
        Some(v) if ZERO_BLIND && v.is_nan() => 0.0,
        Some(v) => v,
    };
    let h = read(at(0, 0));
    if h.is_nan() {
        return None;
    }
    let mut g = -1.0f32;
    let (mut lo, mut hi) = (h, h);
    let mut near = [f32::NAN; 8];
    for (k, &(di, dj)) in DIRECTIONS.iter().enumerate() {
        let b = read(at(di, dj));
        near[k] = b;
        let d = (b - h).abs();
        g = if d > g { d } else { g };
        lo = if b < lo { b } else { lo };
        hi = if b > hi { b } else { hi };
    }
    if span >= 2 {
        let mut far = [f32::NAN; 8];
        for (k, &(di, dj)) in DIRECTIONS.iter().enumerate() {
            let e = read(at(2 * di, 2 * dj));
            far[k] = e;
            lo = if e < lo { e } else { lo };
            hi = if e > hi { e } else { hi };
        }
        if hi - lo > threshold_m {
            for k in 0..8 {
                // This cell at the foot of a step spread over the next two
                // cells.
                let beyond = split_step(near[k] - h, far[k] - near[k]);
                g = if beyond > g { beyond } else { g };
            }
            for k in 0..4 {
                // This cell in the middle of one (the cell the edge runs
                // through), once per axis: DIRECTIONS[7 − k] is the
                // opposite of k, and the step read the other way is the same.
                let across = split_step(h - near[7 - k], near[k] - h);
                g = if across > g { across } else { g };
            }
        }
    }
    (g >= 0.0).then_some(g)
}

/// Sets bits `from..=to` of a bit row (`from` ≤ `to` < 64 · row words).
#[inline]
fn set_bits(row: &mut [u64], from: usize, to: usize) {
    for (w, word) in row.iter_mut().enumerate().take(to / 64 + 1).skip(from / 64) {
        let lo = if w == from / 64 { from % 64 } else { 0 };
        let hi = if w == to / 64 { to % 64 } else { 63 };
        *word |= (u64::MAX >> (63 - (hi - lo))) << lo;
    }
}

/// One bit per cell of a chunk, row by row (`wpr` words per row): the cells
/// a scan must revisit in one derived layer (Eq. 12 or Eq. 13), marked a
/// window row at a time and visited in row order.
#[derive(Debug, Clone)]
struct CellMarks {
    bits: Box<[u64]>,
    /// Whether the chunk is on the grid's list of chunks with marks in this
    /// layer, this scan.
    listed: bool,
}

impl CellMarks {
    fn new(side: usize) -> Self {
        Self { bits: vec![0; side * side.div_ceil(64)].into_boxed_slice(), listed: false }
    }

    /// Marks cells `b0..=b1` of row `a`.
    #[inline]
    fn set_run(&mut self, wpr: usize, a: usize, b0: usize, b1: usize) {
        set_bits(&mut self.bits[a * wpr..(a + 1) * wpr], b0, b1);
    }

    #[inline]
    fn set(&mut self, wpr: usize, a: usize, b: usize) {
        self.bits[a * wpr + b / 64] |= 1 << (b % 64);
    }

    #[inline]
    fn get(&self, wpr: usize, a: usize, b: usize) -> bool {
        self.bits[a * wpr + b / 64] & (1 << (b % 64)) != 0
    }
}

/// Calls `f(l)` for the local index of every cell marked in `bits` (a
/// [`CellMarks`] layer of a chunk of `side` cells, `wpr` words per row), in
/// row order; `clear`: the marks are cleared as they are visited.
#[inline]
fn for_each_marked(bits: &mut [u64], wpr: usize, side: usize, clear: bool, mut f: impl FnMut(usize)) {
    for (i, word) in bits.iter_mut().enumerate() {
        let mut w = if clear { std::mem::take(word) } else { *word };
        while w != 0 {
            f((i / wpr) * side + (i % wpr) * 64 + w.trailing_zeros() as usize);
            w &= w - 1;
        }
    }
}

/// Puts chunk `ci` on `list` (its marks' layer's list) once per scan. The
/// lists' bounds (see `ElevationGrid::new`) are never reached; the check
/// keeps "no allocation" over completeness if they were.
#[inline]
fn list_marked(marks: &mut CellMarks, list: &mut Vec<u32>, ci: usize) {
    if !marks.listed && list.len() < list.capacity() {
        marks.listed = true;
        list.push(ci as u32);
    }
}

/// Cells of a row whose Eq. 13 gradients [`gradient_group`] computes at once.
const GRADIENT_GROUP: usize = 8;

/// [`step_gradient`] for the `GRADIENT_GROUP` consecutive cells of a chunk
/// row from local index `l`, all with their window inside the chunk, as
/// stored gradients (NaN = none): the same operations in the same order per
/// cell, laid out lane by lane so the compiler can run the lanes side by
/// side (a scan refreshes some 4 000 gradients, docs/system.md §10).
#[inline(always)]
fn gradient_group<const ZERO_BLIND: bool>(
    smooth: &[f32],
    l: usize,
    side: usize,
    span: i32,
    threshold_m: f32,
) -> [f32; GRADIENT_GROUP] {
    const G: usize = GRADIENT_GROUP;
    let read = |v: f32| if ZERO_BLIND && v.is_nan() { 0.0 } else { v };
    let lanes = |di: i32, dj: i32| -> [f32; G] {
        let o = (l as isize + di as isize * side as isize + dj as isize) as usize;
        let row: &[f32; G] = smooth[o..o + G].try_into().expect("G cells");
        row.map(read)
    };
    let h = lanes(0, 0);
    let mut g = [-1.0f32; G];
    let (mut lo, mut hi) = (h, h);
    let mut near = [[f32::NAN; G]; 8];
    for (k, &(di, dj)) in DIRECTIONS.iter().enumerate() {
        let b = lanes(di, dj);
        for i in 0..G {
            let d = (b[i] - h[i]).abs();
            g[i] = if d > g[i] { d } else { g[i] };
            lo[i] = if b[i] < lo[i] { b[i] } else { lo[i] };
            hi[i] = if b[i] > hi[i] { b[i] } else { hi[i] };
        }
        near[k] = b;
    }
    if span >= 2 {
        let mut far = [[f32::NAN; G]; 8];
        for (k, &(di, dj)) in DIRECTIONS.iter().enumerate() {
            let e = lanes(2 * di, 2 * dj);
            for i in 0..G {
                lo[i] = if e[i] < lo[i] { e[i] } else { lo[i] };
                hi[i] = if e[i] > hi[i] { e[i] } else { hi[i] };
            }
            far[k] = e;
        }
        for i in 0..G {
            if hi[i] - lo[i] > threshold_m {
                for k in 0..8 {
                    let beyond = split_step(near[k][i] - h[i], far[k][i] - near[k][i]);
                    g[i] = if beyond > g[i] { beyond } else { g[i] };
                }
                for k in 0..4 {
                    let across = split_step(h[i] - near[7 - k][i], near[k][i] - h[i]);
                    g[i] = if across > g[i] { across } else { g[i] };
                }
            }
        }
    }
    // g never holds a NaN (a NaN difference is never selected): below 0 = no known neighbour.
    std::array::from_fn(|i| if h[i].is_nan() || g[i] < 0.0 { f32::NAN } else { g[i] })
}

/// Eq. 8 height quantisation ⌊z / step⌋, saturated to i16 (never the
/// unknown code `i16::MIN`).
pub fn height_steps(z_m: f64, step_m: f64) -> i16 {
    // Clamped first, then ⌊·⌋ as truncation less one below a negative
    // non-integer: the same value as `floor` then clamp, without the libm
    // call `floor` is on x86-64's baseline (no rounding instruction), one per
    // cell of the 100 × 100 tile filled every cycle. NaN stays 0.
    let q = (z_m / step_m).clamp(f64::from(i16::MIN + 1), f64::from(i16::MAX));
    let t = q as i32;
    (if f64::from(t) > q { t - 1 } else { t }) as i16
}

const TOUCHED: u8 = 1;
const MEDIAN_DIRTY: u8 = 2;
const IN_BACKLOG: u8 = 8;
const UPDATED: u8 = 16;

/// One chunk: per-cell arrays, row-major (local row = m mod side).
#[derive(Debug, Clone)]
pub(crate) struct Chunk {
    pub(crate) cm: i32,
    pub(crate) cn: i32,
    /// Running cell height, metres; NaN = never observed.
    pub(crate) est: Box<[f32]>,
    pub(crate) n_obs: Box<[u8]>,
    /// The lower height waiting for free-space evidence (NaN = none), see
    /// the module doc.
    pub(crate) pending: Box<[f32]>,
    /// The height this cell last fed its median windows with (NaN = never).
    pub(crate) seeded: Box<[f32]>,
    /// Median of the known heights around the cell as last fed into the
    /// Gaussian sums (NaN = cell unknown); within ε of the exact median.
    pub(crate) median: Box<[f32]>,
    /// Eq. 12 sums N, D, K over the Gaussian window.
    pub(crate) num: Box<[f64]>,
    pub(crate) den: Box<[f64]>,
    pub(crate) known: Box<[u16]>,
    /// Smoothed, unquantised height, metres; NaN = unknown.
    pub(crate) smooth: Box<[f32]>,
    /// Obstacle memory of Eq. 14: −1 unknown, 0 free, 1..cap obstacle.
    pub(crate) obstacle: Box<[i8]>,
    /// Eq. 13 gradient of the smoothed heights with the blind-area policy
    /// ([`ElevationGrid::gradient_m`]), metres; NaN = none. Kept current
    /// whenever a smoothed height in the cell's 3 × 3 window changes (and,
    /// under `Zero`, when a neighbouring chunk appears), so Eq. 14 and the
    /// front strip read it instead of recomputing it per cell and call.
    pub(crate) grad: Box<[f32]>,
    /// Cells whose smoothed height (Eq. 12) this scan recomputes: within R
    /// of a changed median.
    smooth_marks: CellMarks,
    /// Cells whose stored gradient (Eq. 13) this scan refreshes.
    grad_marks: CellMarks,
    flags: Box<[u8]>,
    /// The chunk's 16 × 16 blocks (bit = block row · 16 + block column, 4 × 4
    /// cells each at the default 64-cell side) with a pending height within
    /// reach of a ray's free-space samples, set in this epoch ([0]) and the
    /// last one ([1]); see [`HOT_EPOCH_SCANS`].
    hot: [[u64; 4]; 2],
    slot: Box<[u16]>,
}

impl Chunk {
    /// `zero_blind`: under `BlindAreaPolicy::Zero` every cell of a new chunk
    /// reads height 0, so its gradient starts at 0 (border cells are then
    /// refreshed against the neighbouring chunks).
    fn new(cm: i32, cn: i32, side: usize, zero_blind: bool) -> Self {
        let cells = side * side;
        Self {
            cm,
            cn,
            est: vec![f32::NAN; cells].into_boxed_slice(),
            n_obs: vec![0; cells].into_boxed_slice(),
            pending: vec![f32::NAN; cells].into_boxed_slice(),
            seeded: vec![f32::NAN; cells].into_boxed_slice(),
            median: vec![f32::NAN; cells].into_boxed_slice(),
            num: vec![0.0; cells].into_boxed_slice(),
            den: vec![0.0; cells].into_boxed_slice(),
            known: vec![0; cells].into_boxed_slice(),
            smooth: vec![f32::NAN; cells].into_boxed_slice(),
            obstacle: vec![-1; cells].into_boxed_slice(),
            grad: vec![if zero_blind { 0.0 } else { f32::NAN }; cells].into_boxed_slice(),
            smooth_marks: CellMarks::new(side),
            grad_marks: CellMarks::new(side),
            flags: vec![0; cells].into_boxed_slice(),
            hot: [[0; 4]; 2],
            slot: vec![0; cells].into_boxed_slice(),
        }
    }
}

/// A cheap hasher for chunk coordinates (SipHash is needlessly slow here and
/// the keys are not attacker-controlled).
#[derive(Default, Clone, Copy)]
pub(crate) struct ChunkHasher(u64);

impl Hasher for ChunkHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn write_i32(&mut self, v: i32) {
        self.0 = (self.0.rotate_left(29) ^ (v as u32 as u64)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

const CACHE_SLOTS: usize = 64;

#[derive(Debug, Clone, Copy)]
struct CacheEntry {
    cm: i32,
    cn: i32,
    /// Arena index + 1; 0 = empty; [`CACHE_MISSING`] = chunk (cm, cn) does
    /// not exist (so the unexplored cells the strip and the windows look at
    /// do not hash into the map every time). Allocating a chunk overwrites
    /// its own slot, so a negative entry never outlives its truth.
    idx: u32,
}

const CACHE_MISSING: u32 = u32::MAX;

/// A cell and where it is stored. Arena indices are stable (chunks are
/// only ever appended), so the per-scan work lists carry them instead of
/// looking each cell up again at every step.
#[derive(Debug, Clone, Copy)]
struct CellAt {
    m: i32,
    n: i32,
    ci: u32,
    l: u32,
}

/// A point aggregated into one cell during the current scan.
#[derive(Debug, Clone, Copy)]
struct Touched {
    at: CellAt,
    sum: f64,
    count: u32,
    min: f32,
    max: f32,
}

/// Reads cells for the front strip ([`crate::flatness::judge_strip`]) with a
/// one-chunk memo (neighbouring strip cells share a chunk), for the grid's
/// blind-area policy (`ZERO_BLIND`: `BlindAreaPolicy::Zero`).
pub(crate) struct StripReader<'a, const ZERO_BLIND: bool> {
    grid: &'a ElevationGrid,
    shift: u32,
    mask: i32,
    side: i32,
    /// Chunk coordinates of the memo; never a real chunk's at first (real
    /// ones are within ±2³⁰ cells >> 3).
    key: (i32, i32),
    /// The memo's chunk; `None`: no such chunk.
    chunk: Option<&'a Chunk>,
}

impl<'a, const ZERO_BLIND: bool> StripReader<'a, ZERO_BLIND> {
    pub(crate) fn new(grid: &'a ElevationGrid) -> Self {
        debug_assert_eq!(ZERO_BLIND, grid.zero_blind());
        let (shift, mask, side) = (grid.shift, grid.mask, grid.side);
        Self { grid, shift, mask, side, key: (i32::MIN, i32::MIN), chunk: None }
    }

    /// [`ElevationGrid::strip_cell`] without the options: (obstacle memory,
    /// height with the blind policy, Eq. 13 gradient) with NaN for none, and
    /// (−1, NaN, NaN) when the chunk does not exist.
    #[inline]
    pub(crate) fn read(&mut self, m: i32, n: i32) -> (i8, f32, f32) {
        let key = (m >> self.shift, n >> self.shift);
        if key != self.key {
            self.key = key;
            self.chunk = self.grid.chunk_index(key.0, key.1).map(|i| &self.grid.chunks[i]);
        }
        let Some(c) = self.chunk else {
            return (tilt3d_shared_types::OBSTACLE_UNKNOWN, f32::NAN, f32::NAN);
        };
        let l = ((m & self.mask) * self.side + (n & self.mask)) as usize;
        let h = c.smooth[l];
        // The stored gradient is NaN whenever the height is.
        (c.obstacle[l], if ZERO_BLIND && h.is_nan() { 0.0 } else { h }, c.grad[l])
    }
}

/// What one scan did to the grid.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GridScanStats {
    /// Cells that received points.
    pub touched_cells: u32,
    /// Cells whose height estimate changed.
    pub changed_cells: u32,
    /// Cells replaced by a change observation (scene changed): raised by a
    /// higher one, or lowered on free-space evidence.
    pub replaced_cells: u32,
    /// Lower observations kept pending for want of free-space evidence.
    pub lowering_deferred: u32,
    /// Cells lowered to their pending height on free-space evidence.
    pub lowered_on_free_space: u32,
    /// Beams whose ray was sampled for free-space evidence (they ended near
    /// a pending height).
    pub rays_sampled: u32,
    pub medians_changed: u32,
    /// Cells whose smoothed height was recomputed (and obstacle memory updated).
    pub smoothed_cells: u32,
    pub obstacle_cells_set: u32,
    /// Touched cells whose smoothing was deferred (degraded mode).
    pub deferred_cells: u32,
    /// Deferred cells worked off from the backlog this scan.
    pub backlog_done: u32,
    /// Deferred cells that did not fit the backlog (smoothed when next seen).
    pub backlog_overflow: u32,
    pub chunks_allocated: u32,
}

/// Which touched cells get their smoothing now (degraded mode, see
/// [`ElevationGrid::end_scan`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearFilter {
    pub x_m: f64,
    pub y_m: f64,
    pub radius_m: f64,
}

/// Backlog cells worked off per non-degraded scan.
pub const BACKLOG_PER_SCAN: usize = 64;
/// Capacity of the degraded-mode backlog.
pub const BACKLOG_CAPACITY: usize = 16_384;

/// The elevation grid with its smoothing, gradient and obstacle layers.
#[derive(Debug)]
pub struct ElevationGrid {
    pub(crate) grid: GridConfig,
    pub(crate) smoothing: SmoothingConfig,
    pub(crate) flatness: FlatnessConfig,
    /// 1 / cell_m for [`cell_index_fast`].
    inv_cell_m: f64,
    shift: u32,
    side: i32,
    mask: i32,
    kernel: GaussianKernel,
    pub(crate) chunks: Vec<Chunk>,
    index: HashMap<(i32, i32), u32, BuildHasherDefault<ChunkHasher>>,
    cache: [Cell<CacheEntry>; CACHE_SLOTS],
    touched: Vec<Touched>,
    /// Cells a ray of this scan crossed well below their height (free-space
    /// evidence), with the ray's height there, metres.
    crossed: Vec<(CellAt, f32)>,
    seeds: Vec<CellAt>,
    /// Touched cells whose change was below ε: still observed (Eq. 14).
    observed: Vec<CellAt>,
    median_dirty: Vec<CellAt>,
    /// The medians that changed (beyond ε) this scan.
    medians_changed: Vec<CellAt>,
    /// Chunks with `smooth_marks` this scan.
    smooth_chunks: Vec<u32>,
    /// Chunks with `grad_marks` this scan: a smoothed height in the cell's
    /// Eq. 13 window may have changed.
    grad_chunks: Vec<u32>,
    /// One chunk's smoothed heights with the ring its border cells' Eq. 13
    /// windows reach ([`Self::fill_padded`]).
    padded: Vec<f32>,
    backlog: Vec<(i32, i32)>,
    backlog_head: usize,
    backlog_len: usize,
    /// Scans begun (the epochs of the chunks' `hot` masks).
    scans_begun: u64,
    /// Cells around a pending height whose rays' samples may reach it.
    hot_radius_cells: i32,
}

/// A ray's free-space samples are only taken near cells that have a pending
/// height (module doc), found through the chunks' `hot` block masks; a mask
/// bit lives for one to two epochs of this many scans after the last lower
/// point or raise that set it (2.6–5.1 s at 25 Hz), which bounds how stale
/// masks can make the tracing cost grow.
pub const HOT_EPOCH_SCANS: u64 = 64;

impl ElevationGrid {
    /// An empty grid. The per-scan work lists are allocated here for the
    /// worst case of `max_points_per_scan` points, so a scan never allocates
    /// except for new chunks.
    pub fn new(
        grid: &GridConfig,
        smoothing: &SmoothingConfig,
        flatness: &FlatnessConfig,
        max_points_per_scan: usize,
    ) -> Self {
        let side = grid.chunk_cells.next_power_of_two().max(8) as i32;
        let kernel = GaussianKernel::new(smoothing);
        let rm = smoothing.median_radius_cells as usize;
        // Touched cells, as many lowered on free-space evidence (capped so),
        // and the backlog's share.
        let seeds_cap = 2 * max_points_per_scan + BACKLOG_PER_SCAN;
        let median_cap = seeds_cap * (2 * rm + 1) * (2 * rm + 1);
        // A changed median's Gaussian or gradient window (2 (R + span) + 1
        // cells across) overlaps at most this many chunks.
        let window = 2 * (kernel.radius as usize + flatness.gradient_span_cells.clamp(1, 2) as usize) + 1;
        let marked_chunks_cap = median_cap * (window.div_ceil(side as usize) + 1).pow(2);
        Self {
            grid: *grid,
            smoothing: *smoothing,
            flatness: *flatness,
            inv_cell_m: 1.0 / grid.cell_m,
            shift: side.trailing_zeros(),
            side,
            mask: side - 1,
            kernel,
            chunks: Vec::new(),
            index: HashMap::default(),
            cache: std::array::from_fn(|_| Cell::new(CacheEntry { cm: 0, cn: 0, idx: 0 })),
            touched: Vec::with_capacity(max_points_per_scan),
            crossed: Vec::with_capacity(max_points_per_scan * grid.free_space_cells as usize),
            seeds: Vec::with_capacity(seeds_cap),
            observed: Vec::with_capacity(max_points_per_scan),
            median_dirty: Vec::with_capacity(median_cap),
            medians_changed: Vec::with_capacity(median_cap),
            smooth_chunks: Vec::with_capacity(marked_chunks_cap),
            grad_chunks: Vec::with_capacity(marked_chunks_cap),
            padded: vec![f32::NAN; (side as usize + 4).pow(2)],
            backlog: Vec::with_capacity(BACKLOG_CAPACITY),
            backlog_head: 0,
            backlog_len: 0,
            scans_begun: 0,
            // The last sample lies margin + (cells − 1) · cell_m back along
            // the ray, at most that far horizontally: this many cells.
            hot_radius_cells: ((grid.free_space_margin_m
                + f64::from(grid.free_space_cells.saturating_sub(1)) * grid.cell_m)
                / grid.cell_m)
                .ceil() as i32,
        }
    }

    pub fn config(&self) -> &GridConfig {
        &self.grid
    }

    pub fn cell_m(&self) -> f64 {
        self.grid.cell_m
    }

    /// Cells per chunk side.
    pub fn chunk_side(&self) -> i32 {
        self.side
    }

    /// Number of allocated chunks.
    pub fn chunk_count(&self) -> usize {
        self.chunks.len()
    }

    /// Bytes held by chunk cell arrays (memory grows with the explored area).
    pub fn chunk_bytes(&self) -> usize {
        let cells = (self.side * self.side) as usize;
        self.chunks.len() * cells * (4 + 1 + 4 + 4 + 4 + 8 + 8 + 2 + 4 + 1 + 4 + 1 + 2)
    }

    pub(crate) fn inv_cell_m(&self) -> f64 {
        self.inv_cell_m
    }

    /// Eq. 8 cell of a world point.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(i32, i32)> {
        let (c, inv) = (self.grid.cell_m, self.inv_cell_m);
        Some((cell_index_fast(x_m, c, inv)?, cell_index_fast(y_m, c, inv)?))
    }

    #[inline]
    fn split(&self, m: i32, n: i32) -> (i32, i32, usize) {
        let local = ((m & self.mask) * self.side + (n & self.mask)) as usize;
        (m >> self.shift, n >> self.shift, local)
    }

    #[inline]
    fn cache_slot(cm: i32, cn: i32) -> usize {
        ((cm.wrapping_mul(31) ^ cn.wrapping_mul(17)) as usize) & (CACHE_SLOTS - 1)
    }

    /// The arena index of chunk (cm, cn), if allocated.
    #[inline]
    fn chunk_index(&self, cm: i32, cn: i32) -> Option<usize> {
        let slot = &self.cache[Self::cache_slot(cm, cn)];
        let e = slot.get();
        if e.idx != 0 && e.cm == cm && e.cn == cn {
            return (e.idx != CACHE_MISSING).then(|| e.idx as usize - 1);
        }
        let Some(&idx) = self.index.get(&(cm, cn)) else {
            slot.set(CacheEntry { cm, cn, idx: CACHE_MISSING });
            return None;
        };
        slot.set(CacheEntry { cm, cn, idx: idx + 1 });
        Some(idx as usize)
    }

    #[inline]
    fn chunk_index_or_alloc(&mut self, cm: i32, cn: i32, stats: &mut GridScanStats) -> usize {
        match self.chunk_index(cm, cn) {
            Some(i) => i,
            None => self.alloc_chunk(cm, cn, stats),
        }
    }

    /// Appends chunk (cm, cn) (exploring new ground: off the steady-state path).
    #[cold]
    #[inline(never)]
    fn alloc_chunk(&mut self, cm: i32, cn: i32, stats: &mut GridScanStats) -> usize {
        let idx = self.chunks.len();
        let zero_blind = self.zero_blind();
        self.chunks.push(Chunk::new(cm, cn, self.side as usize, zero_blind));
        self.index.insert((cm, cn), idx as u32);
        self.cache[Self::cache_slot(cm, cn)].set(CacheEntry { cm, cn, idx: idx as u32 + 1 });
        stats.chunks_allocated += 1;
        if zero_blind {
            // Under `Zero` the new cells read 0 for their neighbours across
            // the chunk border and vice versa: refresh the ring straddling
            // the border, the gradient's reach deep on each side (the
            // interior starts at 0, see Chunk::new).
            let (bm, bn) = (cm << self.shift, cn << self.shift);
            let r = self.gradient_span();
            for m in bm - r..bm + self.side + r {
                let border_row = m < bm + r || m >= bm + self.side - r;
                for n in bn - r..bn + self.side + r {
                    if border_row || n < bn + r || n >= bn + self.side - r {
                        self.refresh_gradient(m, n);
                    }
                }
            }
        }
        idx
    }

    #[inline]
    fn zero_blind(&self) -> bool {
        self.smoothing.blind_area == BlindAreaPolicy::Zero
    }

    /// Eq. 13 of cell (m, n) as [`Self::gradient_m`] defines it, with one
    /// chunk lookup when the window lies inside the cell's chunk.
    #[inline]
    fn compute_gradient(&self, ci: usize, l: usize, m: i32, n: i32) -> Option<f32> {
        let span = self.gradient_span();
        if !self.inside(m, n, span) {
            return self.gradient_m(m, n);
        }
        let (side, smooth) = (self.side, &self.chunks[ci].smooth);
        let at = |di: i32, dj: i32| Some(smooth[(l as i32 + di * side + dj) as usize]);
        if self.zero_blind() {
            step_gradient::<true>(span, self.threshold_m(), at)
        } else {
            step_gradient::<false>(span, self.threshold_m(), at)
        }
    }

    /// Eq. 13's reach (`FlatnessConfig::gradient_span_cells`).
    #[inline]
    fn gradient_span(&self) -> i32 {
        self.flatness.gradient_span_cells.clamp(1, 2) as i32
    }

    /// Eq. 14's threshold, metres.
    #[inline]
    fn threshold_m(&self) -> f32 {
        (self.flatness.threshold_cm / 100.0) as f32
    }

    /// Recomputes the stored gradient of cell (m, n), if its chunk exists.
    fn refresh_gradient(&mut self, m: i32, n: i32) {
        if let Some((ci, l)) = self.locate(m, n) {
            let g = self.compute_gradient(ci, l, m, n);
            self.chunks[ci].grad[l] = g.unwrap_or(f32::NAN);
        }
    }

    /// (arena index, local index) of cell (m, n), if its chunk exists.
    #[inline]
    pub(crate) fn locate(&self, m: i32, n: i32) -> Option<(usize, usize)> {
        let (cm, cn, l) = self.split(m, n);
        Some((self.chunk_index(cm, cn)?, l))
    }

    fn locate_or_alloc(&mut self, m: i32, n: i32, stats: &mut GridScanStats) -> (usize, usize) {
        let (cm, cn, l) = self.split(m, n);
        (self.chunk_index_or_alloc(cm, cn, stats), l)
    }

    /// Whether the window of radius `r` around (m, n) lies inside one chunk.
    #[inline]
    fn inside(&self, m: i32, n: i32, r: i32) -> bool {
        let (lm, ln) = (m & self.mask, n & self.mask);
        lm >= r && lm + r < self.side && ln >= r && ln + r < self.side
    }

    /// Runs `f(chunk, local, di, dj)` on every existing cell of the window of
    /// radius `r` around (m, n). One chunk lookup when the window lies inside
    /// the centre's chunk (the usual case), per-cell lookups otherwise.
    #[inline]
    fn for_window(&self, m: i32, n: i32, r: i32, mut f: impl FnMut(&Chunk, usize, i32, i32)) {
        let (lm, ln) = (m & self.mask, n & self.mask);
        if lm >= r && lm + r < self.side && ln >= r && ln + r < self.side {
            let Some((ci, centre)) = self.locate(m, n) else { return };
            let c = &self.chunks[ci];
            for di in -r..r + 1 {
                let row = (centre as i32 + di * self.side) as usize;
                for dj in -r..r + 1 {
                    f(c, (row as i32 + dj) as usize, di, dj);
                }
            }
        } else {
            for di in -r..r + 1 {
                for dj in -r..r + 1 {
                    if let Some((ci, l)) = self.locate(m + di, n + dj) {
                        f(&self.chunks[ci], l, di, dj);
                    }
                }
            }
        }
    }

    /// Starts a scan's observations.
    pub fn begin_scan(&mut self) {
        debug_assert!(self.touched.is_empty());
        self.touched.clear();
        self.crossed.clear();
        self.scans_begun += 1;
        if self.scans_begun.is_multiple_of(HOT_EPOCH_SCANS) {
            for c in &mut self.chunks {
                c.hot = [[0; 4], c.hot[0]];
            }
        }
    }

    /// log₂ of a `hot` block's side in cells: 16 blocks per chunk side.
    #[inline]
    fn hot_block_shift(&self) -> u32 {
        self.shift.saturating_sub(4)
    }

    /// Marks the `hot` blocks within [`Self::hot_radius_cells`] of cell
    /// (m, n) in every existing chunk they fall in.
    fn mark_hot(&mut self, m: i32, n: i32) {
        let r = self.hot_radius_cells;
        let block_shift = self.hot_block_shift();
        for cm in (m - r) >> self.shift..=(m + r) >> self.shift {
            for cn in (n - r) >> self.shift..=(n + r) >> self.shift {
                let Some(ci) = self.chunk_index(cm, cn) else { continue };
                let (bm, bn) = (cm << self.shift, cn << self.shift);
                let (a0, a1) = ((m - r - bm).max(0) >> block_shift, (m + r - bm).min(self.side - 1) >> block_shift);
                let (b0, b1) = ((n - r - bn).max(0) >> block_shift, (n + r - bn).min(self.side - 1) >> block_shift);
                let c = &mut self.chunks[ci];
                for a in a0..=a1 {
                    for b in b0..=b1 {
                        let bit = (a * 16 + b) as usize;
                        c.hot[0][bit >> 6] |= 1u64 << (bit & 63);
                    }
                }
            }
        }
    }

    /// Adds one world point (metres) to the current scan. `false` (and no
    /// effect) when it lies outside the map's height band or index range.
    pub fn add_point(&mut self, x_m: f64, y_m: f64, z_m: f64, stats: &mut GridScanStats) -> bool {
        self.add_point_cell(x_m, y_m, z_m, stats).is_some()
    }

    /// [`Self::add_point`] returning the point's Eq. 8 cell when it was added.
    pub fn add_point_cell(&mut self, x_m: f64, y_m: f64, z_m: f64, stats: &mut GridScanStats) -> Option<(i32, i32)> {
        self.add_point_at(x_m, y_m, z_m, stats).map(|at| (at.m, at.n))
    }

    #[inline(always)]
    fn add_point_at(&mut self, x_m: f64, y_m: f64, z_m: f64, stats: &mut GridScanStats) -> Option<CellAt> {
        if !(z_m >= self.grid.min_height_m && z_m <= self.grid.max_height_m) {
            return None;
        }
        let (m, n) = self.cell_of(x_m, y_m)?;
        let z = z_m as f32;
        let (ci, l) = self.locate_or_alloc(m, n, stats);
        let c = &mut self.chunks[ci];
        if c.flags[l] & TOUCHED == 0 {
            if self.touched.len() == self.touched.capacity() {
                return None; // more points than the scan's declared maximum
            }
            c.flags[l] |= TOUCHED;
            c.slot[l] = self.touched.len() as u16;
            let at = CellAt { m, n, ci: ci as u32, l: l as u32 };
            self.touched.push(Touched { at, sum: f64::from(z), count: 1, min: z, max: z });
        } else {
            let t = &mut self.touched[c.slot[l] as usize];
            t.sum += f64::from(z);
            t.count += 1;
            t.min = t.min.min(z);
            t.max = t.max.max(z);
        }
        Some(CellAt { m, n, ci: ci as u32, l: l as u32 })
    }

    /// [`Self::add_point_cell`] for a beam's end point `point_m` at
    /// `range_m` from the scanner centre along the unit vector `dir` (world
    /// frame, metres), plus the free-space evidence of its ray (module doc):
    /// walking back from the end point, past the last `free_space_margin_m`,
    /// `free_space_cells` samples one cell apart along the ray. A sampled
    /// cell (other than the end point's) whose height stands more than
    /// `free_space_tolerance_m` above the ray there is noted, and
    /// [`Self::end_scan`] lowers it to its pending height.
    #[inline]
    pub fn add_beam_cell(
        &mut self,
        point_m: [f64; 3],
        dir: [f64; 3],
        range_m: f64,
        stats: &mut GridScanStats,
    ) -> Option<(i32, i32)> {
        let end = self.add_point_at(point_m[0], point_m[1], point_m[2], stats)?;
        let k = self.grid.free_space_cells;
        let (side, mask) = (self.side, self.mask);
        let (em, en) = (end.m & mask, end.n & mask);
        // Nothing pending within reach of the samples: nothing to lower.
        let block_shift = self.hot_block_shift();
        let bit = (((em >> block_shift) << 4) | (en >> block_shift)) as usize;
        let hot = &self.chunks[end.ci as usize].hot;
        let is_hot = ((hot[0][bit >> 6] | hot[1][bit >> 6]) >> (bit & 63)) & 1 != 0;
        // A near-vertical ray (within ~6° of it) crosses no column but its own.
        if k == 0 || !is_hot || dir[0] * dir[0] + dir[1] * dir[1] <= 0.01 {
            return Some((end.m, end.n));
        }
        stats.rays_sampled += 1;
        // In cell units, so a sample's cell is a floor (no exactness needed
        // at a boundary: either cell is one the ray touched).
        let inv = self.inv_cell_m;
        let (gx, gy) = (dir[0] * inv, dir[1] * inv);
        let (qx, qy) = (point_m[0] * inv, point_m[1] * inv);
        let step = self.grid.cell_m;
        let tol = self.grid.free_space_tolerance_m as f32;
        let floor = |q: f64| {
            let t = q as i32;
            if f64::from(t) > q { t - 1 } else { t }
        };
        let mut s = self.grid.free_space_margin_m;
        let mut last = (end.m, end.n);
        for _ in 0..k {
            if s >= range_m {
                break;
            }
            let (a, b) = (floor(qx - gx * s), floor(qy - gy * s));
            let z = (point_m[2] - dir[2] * s) as f32;
            s += step;
            // The end point's own cell proves nothing (module doc); a cell
            // sampled twice counts once.
            if (a, b) == last || (a == end.m && b == end.n) {
                continue;
            }
            last = (a, b);
            // Usually inside the end point's chunk: no lookup.
            let (la, lb) = (em + (a - end.m), en + (b - end.n));
            let (ci, l) = if la >= 0 && la < side && lb >= 0 && lb < side {
                (end.ci as usize, (la * side + lb) as usize)
            } else {
                match self.locate(a, b) {
                    Some(v) => v,
                    None => continue,
                }
            };
            // NaN (unknown) compares false: nothing to lower.
            if self.chunks[ci].est[l] - tol > z && self.crossed.len() < self.crossed.capacity() {
                self.crossed.push((CellAt { m: a, n: b, ci: ci as u32, l: l as u32 }, z));
            }
        }
        Some((end.m, end.n))
    }

    /// The cells that received points in the last scan.
    pub fn last_touched(&self) -> impl Iterator<Item = (i32, i32)> + '_ {
        self.touched.iter().map(|t| (t.at.m, t.at.n))
    }

    /// Ends the scan: folds the observations into the cell heights and runs
    /// median, Gaussian, gradient and obstacle memory on the affected cells.
    /// With `near` set (degraded mode) touched cells outside it get their
    /// heights but their smoothing is deferred to a bounded backlog that
    /// non-degraded scans work off; the front strip is inside `near`.
    pub fn end_scan(&mut self, near: Option<NearFilter>, stats: &mut GridScanStats) {
        self.seeds.clear();
        self.observed.clear();
        let replace = self.grid.replace_threshold_m as f32;
        let cap = self.grid.max_averaged_observations.clamp(1, 255) as u8;
        stats.touched_cells = self.touched.len() as u32;
        for k in 0..self.touched.len() {
            let t = self.touched[k];
            let (ci, l) = (t.at.ci as usize, t.at.l as usize);
            let c = &mut self.chunks[ci];
            c.flags[l] &= !TOUCHED;
            let obs = if t.max - t.min > replace { t.max } else { (t.sum / f64::from(t.count)) as f32 };
            let old = c.est[l];
            let mut now_pending = false;
            if old.is_nan() || obs - old > replace {
                // First sight, or something now stands higher: taken at once;
                // the old height is what free-space evidence may go back to.
                if !old.is_nan() {
                    stats.replaced_cells += 1;
                    now_pending = true;
                }
                c.pending[l] = old;
                c.est[l] = obs;
                c.n_obs[l] = 1;
            } else if old - obs > replace {
                // Lower: no proof the top is gone (module doc); keep the
                // highest such height for free-space evidence to apply.
                stats.lowering_deferred += 1;
                let p = c.pending[l];
                c.pending[l] = if p.is_nan() { obs } else { p.max(obs) };
                now_pending = true;
            } else {
                let n = c.n_obs[l].saturating_add(1).min(cap);
                c.n_obs[l] = n;
                c.est[l] = old + (obs - old) / f32::from(n);
            }
            if c.est[l].to_bits() != old.to_bits() {
                stats.changed_cells += 1;
            }
            if now_pending {
                // From the next scan on, rays ending near it sample it.
                self.mark_hot(t.at.m, t.at.n);
            }
            self.feed(t.at, near, stats);
        }
        self.touched.clear();
        // Free-space evidence of this scan's rays: lower to the pending
        // height when the ray passed above it.
        for k in 0..self.crossed.len() {
            let (at, ray_z) = self.crossed[k];
            let c = &mut self.chunks[at.ci as usize];
            let l = at.l as usize;
            let (old, p) = (c.est[l], c.pending[l]);
            if p > ray_z {
                // The ray passed below the pending height as well: that one
                // is gone too; wait for the next lower point.
                c.pending[l] = f32::NAN;
                continue;
            }
            if p.is_nan() || old - p <= replace {
                continue;
            }
            if self.seeds.len() + BACKLOG_PER_SCAN >= self.seeds.capacity() {
                break; // the rest stay pending: their rays cross them again
            }
            c.est[l] = p;
            c.n_obs[l] = 1;
            c.pending[l] = f32::NAN;
            stats.replaced_cells += 1;
            stats.lowered_on_free_space += 1;
            stats.changed_cells += 1;
            self.feed(at, near, stats);
        }
        self.crossed.clear();
        if near.is_none() {
            let mut done = 0;
            while done < BACKLOG_PER_SCAN && self.backlog_len > 0 {
                let (m, n) = self.backlog[self.backlog_head];
                self.backlog_head = (self.backlog_head + 1) % BACKLOG_CAPACITY;
                self.backlog_len -= 1;
                // A backlog cell was touched, so its chunk exists (chunks are never dropped).
                if let Some((ci, l)) = self.locate(m, n) {
                    self.chunks[ci].flags[l] &= !IN_BACKLOG;
                    self.seeds.push(CellAt { m, n, ci: ci as u32, l: l as u32 });
                }
                done += 1;
            }
            stats.backlog_done = done as u32;
        }
        self.propagate_seeds(stats);
    }

    /// Queues an observed cell for propagation: a seed (or, in degraded mode
    /// far from the robot, the backlog) when its height moved by ε or more,
    /// else an observation for Eq. 14 only.
    #[inline(always)]
    fn feed(&mut self, at: CellAt, near: Option<NearFilter>, stats: &mut GridScanStats) {
        let eps = self.smoothing.propagate_epsilon_m as f32;
        let cell = self.grid.cell_m;
        let (ci, l) = (at.ci as usize, at.l as usize);
        let c = &mut self.chunks[ci];
        // Below ε the change is not propagated (SmoothingConfig::propagate_epsilon_m);
        // `seeded` keeps the value the medians around last saw. The cell
        // was still observed: its obstacle memory is updated (Eq. 14).
        let fed = c.seeded[l];
        if !fed.is_nan() && (c.est[l] - fed).abs() < eps.max(f32::MIN_POSITIVE) {
            self.observed.push(at);
            return;
        }
        c.seeded[l] = c.est[l];
        let defer = near.is_some_and(|f| {
            let (x, y) = ((f64::from(at.m) + 0.5) * cell, (f64::from(at.n) + 0.5) * cell);
            (x - f.x_m).hypot(y - f.y_m) > f.radius_m
        });
        if defer {
            stats.deferred_cells += 1;
            if c.flags[l] & IN_BACKLOG == 0 {
                if self.backlog_len < BACKLOG_CAPACITY {
                    c.flags[l] |= IN_BACKLOG;
                    let i = (self.backlog_head + self.backlog_len) % BACKLOG_CAPACITY;
                    if i == self.backlog.len() {
                        self.backlog.push((at.m, at.n));
                    } else {
                        self.backlog[i] = (at.m, at.n);
                    }
                    self.backlog_len += 1;
                } else {
                    stats.backlog_overflow += 1;
                }
            }
        } else {
            // Within capacity: touched cells ≤ max points, lowered ones are
            // capped at as many in `end_scan`, then the backlog's share.
            self.seeds.push(at);
        }
    }

    /// Median → Gaussian sums → smoothed height → gradient → obstacle memory
    /// for the cells around `self.seeds`.
    fn propagate_seeds(&mut self, stats: &mut GridScanStats) {
        let rm = self.smoothing.median_radius_cells as i32;
        let side = self.side;
        // 1. Median windows of the changed cells (only known cells have a
        //    median; an unknown one is the Gaussian's to fill).
        self.median_dirty.clear();
        for k in 0..self.seeds.len() {
            let s = self.seeds[k];
            if self.inside(s.m, s.n, rm) {
                let c = &mut self.chunks[s.ci as usize];
                for di in -rm..rm + 1 {
                    for dj in -rm..rm + 1 {
                        let l = (s.l as i32 + di * side + dj) as usize;
                        if c.flags[l] & MEDIAN_DIRTY == 0 && !c.est[l].is_nan() {
                            c.flags[l] |= MEDIAN_DIRTY;
                            self.median_dirty.push(CellAt { m: s.m + di, n: s.n + dj, ci: s.ci, l: l as u32 });
                        }
                    }
                }
                continue;
            }
            for di in -rm..rm + 1 {
                for dj in -rm..rm + 1 {
                    let (a, b) = (s.m + di, s.n + dj);
                    let Some((ci, l)) = self.locate(a, b) else { continue };
                    let c = &mut self.chunks[ci];
                    if c.flags[l] & MEDIAN_DIRTY == 0 && !c.est[l].is_nan() {
                        c.flags[l] |= MEDIAN_DIRTY;
                        self.median_dirty.push(CellAt { m: a, n: b, ci: ci as u32, l: l as u32 });
                    }
                }
            }
        }
        // 2. Recompute those medians; spread each change beyond ε into the sums.
        let wpr = self.mark_row_words();
        let r = self.kernel.radius;
        let kside = self.kernel.side();
        let eps = self.smoothing.propagate_epsilon_m as f32;
        // Only vals[..cnt] is read, so one buffer serves every window.
        let mut vals = [0f32; MAX_MEDIAN_WINDOW];
        self.medians_changed.clear();
        for k in 0..self.median_dirty.len() {
            let d = self.median_dirty[k];
            let (m, n, ci, l) = (d.m, d.n, d.ci as usize, d.l as usize);
            let mut cnt = 0usize;
            if self.inside(m, n, rm) {
                let c = &self.chunks[ci];
                let ws = (2 * rm + 1) as usize;
                for di in -rm..rm + 1 {
                    let t0 = (l as i32 + di * side - rm) as usize;
                    for &v in &c.est[t0..t0 + ws] {
                        if !v.is_nan() && cnt < MAX_MEDIAN_WINDOW {
                            vals[cnt] = v;
                            cnt += 1;
                        }
                    }
                }
            } else {
                self.for_window(m, n, rm, |c, l, _, _| {
                    let v = c.est[l];
                    if !v.is_nan() && cnt < MAX_MEDIAN_WINDOW {
                        vals[cnt] = v;
                        cnt += 1;
                    }
                });
            }
            let Some(new) = median_of(&mut vals[..cnt]) else { continue };
            let c = &mut self.chunks[ci];
            c.flags[l] &= !MEDIAN_DIRTY;
            let old = c.median[l];
            let became_known = old.is_nan();
            if !became_known && (new - old).abs() < eps.max(f32::MIN_POSITIVE) {
                continue;
            }
            c.median[l] = new;
            stats.medians_changed += 1;
            // Never full: one entry per dirty median at most.
            if self.medians_changed.len() < self.medians_changed.capacity() {
                self.medians_changed.push(d);
            }
            let delta = if became_known { f64::from(new) } else { f64::from(new) - f64::from(old) };
            if self.inside(m, n, r) {
                // Row by row: one bounds check per row and layer.
                let c = &mut self.chunks[ci];
                list_marked(&mut c.smooth_marks, &mut self.smooth_chunks, ci);
                let (lm, ln) = (l / side as usize, l % side as usize);
                let ks = kside as usize;
                for (i, weights) in self.kernel.weights.chunks_exact(ks).enumerate() {
                    let di = i as i32 - r;
                    let t0 = (l as i32 + di * side - r) as usize;
                    for (num, &w) in c.num[t0..t0 + ks].iter_mut().zip(weights) {
                        *num += w * delta;
                    }
                    if became_known {
                        for ((den, known), &w) in
                            c.den[t0..t0 + ks].iter_mut().zip(&mut c.known[t0..t0 + ks]).zip(weights)
                        {
                            *den += w;
                            *known = known.saturating_add(1);
                        }
                    }
                    let a = (lm as i32 + di) as usize;
                    c.smooth_marks.set_run(wpr, a, ln - r as usize, ln + r as usize);
                }
                continue;
            }
            for di in -r..r + 1 {
                for dj in -r..r + 1 {
                    let w = self.kernel.weight(di, dj);
                    let (ci, t) = self.locate_or_alloc(m + di, n + dj, stats);
                    let c = &mut self.chunks[ci];
                    c.num[t] += w * delta;
                    if became_known {
                        c.den[t] += w;
                        c.known[t] = c.known[t].saturating_add(1);
                    }
                    list_marked(&mut c.smooth_marks, &mut self.smooth_chunks, ci);
                    c.smooth_marks.set(wpr, t / side as usize, t % side as usize);
                }
            }
        }
        // 3. Smoothed heights (Eq. 12) of every cell whose sums changed;
        //    with edge keeping, an observed cell's within `keep_observed_m`
        //    of its own height.
        let min_fill = self.smoothing.min_known_for_fill as u16;
        let keep = self.smoothing.keep_observed_m as f32;
        let side_u = side as usize;
        let mut smoothed = 0u32;
        for k in 0..self.smooth_chunks.len() {
            let c = &mut self.chunks[self.smooth_chunks[k] as usize];
            for_each_marked(&mut c.smooth_marks.bits, wpr, side_u, false, |l| {
                smoothed += 1;
                let has_own = !c.median[l].is_nan();
                let mut z = if (has_own || c.known[l] >= min_fill) && c.den[l] > 0.0 {
                    (c.num[l] / c.den[l]) as f32
                } else {
                    f32::NAN
                };
                let own = c.est[l];
                if keep > 0.0 && !own.is_nan() && !z.is_nan() {
                    z = z.clamp(own - keep, own + keep);
                }
                c.smooth[l] = z;
            });
        }
        stats.smoothed_cells = smoothed;
        // A smoothed height changes only within R of a changed median, so
        // the gradients to refresh lie within R + the gradient's reach of
        // one (a superset of the cells whose window holds a changed height:
        // recomputing a gradient whose window did not change gives the same
        // value). Marked once every chunk the sums reach exists.
        let reach = r + self.gradient_span();
        for k in 0..self.medians_changed.len() {
            let d = self.medians_changed[k];
            self.mark_gradient_window(d, reach);
        }
        // 4. Gradient (Eq. 13) of every cell whose window changed...
        self.refresh_marked_gradients();
        // 5. ...and obstacle memory (Eq. 14) on the smoothed and observed
        //    cells: this scan's observation of them.
        let thr_m = self.threshold_m();
        let flatness = self.flatness;
        let mut observe = |memory: &mut i8, g: f32| {
            if !g.is_nan() {
                let mem = obstacle_update(*memory, g > thr_m, &flatness);
                if mem > 0 {
                    stats.obstacle_cells_set += 1;
                }
                *memory = mem;
            }
        };
        // Once per cell and scan: the observed cells that were not smoothed
        // (those follow from the marks)...
        for k in 0..self.observed.len() {
            let d = self.observed[k];
            let (c, l) = (&mut self.chunks[d.ci as usize], d.l as usize);
            if c.flags[l] & UPDATED != 0 || c.smooth_marks.get(wpr, l / side_u, l % side_u) {
                continue;
            }
            c.flags[l] |= UPDATED;
            observe(&mut c.obstacle[l], c.grad[l]);
        }
        for k in 0..self.observed.len() {
            let d = self.observed[k];
            self.chunks[d.ci as usize].flags[d.l as usize] &= !UPDATED;
        }
        // ...and the smoothed ones, clearing the marks.
        for k in 0..self.smooth_chunks.len() {
            let c = &mut self.chunks[self.smooth_chunks[k] as usize];
            c.smooth_marks.listed = false;
            for_each_marked(&mut c.smooth_marks.bits, wpr, side_u, true, |l| observe(&mut c.obstacle[l], c.grad[l]));
        }
        self.smooth_chunks.clear();
        // Medians skipped above were left flagged; clear them.
        for k in 0..self.median_dirty.len() {
            let d = self.median_dirty[k];
            self.chunks[d.ci as usize].flags[d.l as usize] &= !MEDIAN_DIRTY;
        }
    }

    /// Words per row of cells of a chunk's [`CellMarks`].
    #[inline]
    fn mark_row_words(&self) -> usize {
        (self.side as usize).div_ceil(64)
    }

    /// Marks the existing cells of the window of radius `r` around `d` for a
    /// gradient refresh, a row of the window at a time in each chunk it
    /// overlaps.
    #[inline]
    fn mark_gradient_window(&mut self, d: CellAt, r: i32) {
        let wpr = self.mark_row_words();
        let (m0, m1, n0, n1) = (d.m - r, d.m + r, d.n - r, d.n + r);
        for cm in (m0 >> self.shift)..=(m1 >> self.shift) {
            for cn in (n0 >> self.shift)..=(n1 >> self.shift) {
                let Some(ci) = self.chunk_index(cm, cn) else { continue };
                let (bm, bn) = (cm << self.shift, cn << self.shift);
                let (a0, a1) = ((m0 - bm).max(0) as usize, (m1 - bm).min(self.side - 1) as usize);
                let (b0, b1) = ((n0 - bn).max(0) as usize, (n1 - bn).min(self.side - 1) as usize);
                let marks = &mut self.chunks[ci].grad_marks;
                list_marked(marks, &mut self.grad_chunks, ci);
                for a in a0..=a1 {
                    marks.set_run(wpr, a, b0, b1);
                }
            }
        }
    }

    /// Copies the smoothed heights of chunk `ci` with a ring `s` cells deep
    /// from its neighbours into `self.padded` (row stride side + 2s), the
    /// blind-area policy applied: an unknown cell of an existing chunk reads
    /// 0 under `Zero`, a cell of no chunk stays NaN (as [`Self::gradient_m`]
    /// reads them).
    fn fill_padded(&mut self, ci: usize, s: usize) {
        let side = self.side as usize;
        let stride = side + 2 * s;
        let zero_blind = self.zero_blind();
        let (cm, cn) = (self.chunks[ci].cm, self.chunks[ci].cn);
        let read = |v: f32| if zero_blind && v.is_nan() { 0.0 } else { v };
        // Nine blocks: the chunk and its eight neighbours' strips.
        for dcm in -1i32..=1 {
            for dcn in -1i32..=1 {
                // Rows and columns of the padded buffer this block fills, and
                // where they start in the neighbour.
                let span = |d: i32| match d {
                    -1 => (0, s, side - s),
                    0 => (s, side, 0),
                    _ => (s + side, s, 0),
                };
                let (pr, rows, sr) = span(dcm);
                let (pc, cols, sc) = span(dcn);
                let src = if (dcm, dcn) == (0, 0) { Some(ci) } else { self.chunk_index(cm + dcm, cn + dcn) };
                for i in 0..rows {
                    let dst = &mut self.padded[(pr + i) * stride + pc..][..cols];
                    match src {
                        Some(k) => {
                            let from = &self.chunks[k].smooth[(sr + i) * side + sc..][..cols];
                            for (d, &v) in dst.iter_mut().zip(from) {
                                *d = read(v);
                            }
                        }
                        None => dst.fill(f32::NAN),
                    }
                }
            }
        }
    }

    /// Recomputes the stored gradient of every marked cell, row by row, a
    /// [`GRADIENT_GROUP`] of cells at a time on the chunk's padded heights
    /// (a group's unmarked cells get the value they already hold: the stored
    /// gradients are current), and clears the marks.
    fn refresh_marked_gradients(&mut self) {
        const G: usize = GRADIENT_GROUP;
        let (span, thr_m) = (self.gradient_span(), self.threshold_m());
        let (side, wpr) = (self.side as usize, self.mark_row_words());
        let s = span as usize;
        let stride = side + 2 * s;
        for k in 0..self.grad_chunks.len() {
            let ci = self.grad_chunks[k] as usize;
            self.chunks[ci].grad_marks.listed = false;
            self.fill_padded(ci, s);
            let c = &mut self.chunks[ci];
            for a in 0..side {
                for w in 0..wpr {
                    let mut bits = std::mem::take(&mut c.grad_marks.bits[a * wpr + w]);
                    while bits != 0 {
                        // The group from the first marked cell, moved back to
                        // end at the row's end.
                        let ln = (w * 64 + bits.trailing_zeros() as usize).min(side - G);
                        let out = gradient_group::<false>(&self.padded, (a + s) * stride + ln + s, stride, span, thr_m);
                        c.grad[a * side + ln..][..G].copy_from_slice(&out);
                        // The group's marks, in this word and the next (the
                        // group starts in this word: ln ≥ 64 w, as side − G ≥
                        // 64 (wpr − 1)).
                        let group = ((1u128 << G) - 1) << (ln - w * 64);
                        bits &= !(group as u64);
                        if w + 1 < wpr {
                            c.grad_marks.bits[a * wpr + w + 1] &= !((group >> 64) as u64);
                        }
                    }
                }
            }
        }
        self.grad_chunks.clear();
    }

    /// The smoothed height of cell (m, n), metres, with the blind-area policy
    /// applied: under `Zero` a never-filled cell of an allocated chunk (the
    /// explored area) reads as the wheel-contact plane (docs/system.md §6.4).
    #[inline]
    pub fn smoothed_m(&self, m: i32, n: i32) -> Option<f32> {
        let (ci, l) = self.locate(m, n)?;
        let v = self.chunks[ci].smooth[l];
        if v.is_nan() {
            return (self.smoothing.blind_area == BlindAreaPolicy::Zero).then_some(0.0);
        }
        Some(v)
    }

    /// One lookup for the strip verdict: (obstacle memory, smoothed height
    /// with the blind policy, Eq. 13 gradient) of cell (m, n); `None` when
    /// its chunk does not exist.
    #[inline]
    pub fn strip_cell(&self, m: i32, n: i32) -> Option<(i8, Option<f32>, Option<f32>)> {
        let (ci, l) = self.locate(m, n)?;
        let c = &self.chunks[ci];
        let mut h = c.smooth[l];
        if h.is_nan() && self.zero_blind() {
            h = 0.0;
        }
        if h.is_nan() {
            return Some((c.obstacle[l], None, None));
        }
        let g = c.grad[l];
        Some((c.obstacle[l], Some(h), (!g.is_nan()).then_some(g)))
    }

    /// The raw (unsmoothed, unquantised) height estimate of cell (m, n).
    pub fn raw_m(&self, m: i32, n: i32) -> Option<f32> {
        let (ci, l) = self.locate(m, n)?;
        let v = self.chunks[ci].est[l];
        (!v.is_nan()).then_some(v)
    }

    /// The smoothed height in 2 cm steps (Eq. 8 representation).
    pub fn elevation_steps(&self, m: i32, n: i32) -> Option<i16> {
        self.smoothed_m(m, n).map(|z| height_steps(f64::from(z), self.grid.height_step_m))
    }

    /// Obstacle memory of cell (m, n): −1 unknown, 0 free, ≥ 1 obstacle.
    #[inline]
    pub fn obstacle(&self, m: i32, n: i32) -> i8 {
        match self.locate(m, n) {
            Some((ci, l)) => self.chunks[ci].obstacle[l],
            None => tilt3d_shared_types::OBSTACLE_UNKNOWN,
        }
    }

    /// Eq. 13 on the unquantised smoothed heights: the largest |difference|
    /// to a known 8-neighbour (and, with `gradient_span_cells` 2, across a
    /// step spread over two cells), metres. `None` when the cell or all its
    /// neighbours are unknown.
    pub fn gradient_m(&self, m: i32, n: i32) -> Option<f32> {
        self.locate(m, n)?;
        let at = |di: i32, dj: i32| self.locate(m + di, n + dj).map(|(ci, l)| self.chunks[ci].smooth[l]);
        if self.zero_blind() {
            step_gradient::<true>(self.gradient_span(), self.threshold_m(), at)
        } else {
            step_gradient::<false>(self.gradient_span(), self.threshold_m(), at)
        }
    }

    /// Overwrites a cell's obstacle memory (tests and tools).
    pub fn set_obstacle(&mut self, m: i32, n: i32, value: i8) {
        let mut st = GridScanStats::default();
        let (ci, l) = self.locate_or_alloc(m, n, &mut st);
        self.chunks[ci].obstacle[l] = value;
    }

    /// Takes a cell as another map has it: its smoothed height (Eq. 12,
    /// already smoothed there; NaN = unknown) and obstacle memory (Eq. 14).
    /// The fleet server merges robots' tiles so; imported cells are not
    /// smoothed again, and their gradient is left unknown.
    pub fn import_cell(&mut self, m: i32, n: i32, smooth_m: f32, obstacle: i8) {
        let mut st = GridScanStats::default();
        let (ci, l) = self.locate_or_alloc(m, n, &mut st);
        let c = &mut self.chunks[ci];
        c.est[l] = smooth_m;
        c.smooth[l] = smooth_m;
        c.obstacle[l] = obstacle;
        c.grad[l] = f32::NAN;
    }

    /// Forgetting (docs/system.md §9): −1 on every obstacle cell (memory ≥ 1) of
    /// the `side_cells`² square centred on cell (m, n). Returns the number of
    /// cells decremented.
    pub fn forget_square(&mut self, m: i32, n: i32, side_cells: u32) -> u32 {
        let half = side_cells as i32 / 2;
        let (m0, m1) = (m - half, m - half + side_cells as i32 - 1);
        let (n0, n1) = (n - half, n - half + side_cells as i32 - 1);
        let mut count = 0;
        for cm in (m0 >> self.shift)..=(m1 >> self.shift) {
            for cn in (n0 >> self.shift)..=(n1 >> self.shift) {
                let Some(ci) = self.chunk_index(cm, cn) else { continue };
                let base_m = cm << self.shift;
                let base_n = cn << self.shift;
                let (a0, a1) = ((m0 - base_m).max(0), (m1 - base_m).min(self.side - 1));
                let (b0, b1) = ((n0 - base_n).max(0), (n1 - base_n).min(self.side - 1));
                let side = self.side;
                let c = &mut self.chunks[ci];
                for a in a0..=a1 {
                    let row = (a * side) as usize;
                    for v in &mut c.obstacle[row + b0 as usize..=row + b1 as usize] {
                        if *v >= 1 {
                            *v -= 1;
                            count += 1;
                        }
                    }
                }
            }
        }
        count
    }

    /// Calls `f(a, b0, chunk, l0, len)` for every run of cells of the
    /// rectangle m ∈ [m0, m0+rows), n ∈ [n0, n0+cols) that lies in one row
    /// of an allocated chunk: rectangle cells (a, b0..b0+len) are the
    /// chunk's local cells l0..l0+len. Chunk by chunk, a row at a time, so
    /// callers work on slices (tiles and exports).
    pub(crate) fn for_rect(
        &self,
        m0: i32,
        n0: i32,
        rows: usize,
        cols: usize,
        mut f: impl FnMut(usize, usize, &Chunk, usize, usize),
    ) {
        if rows == 0 || cols == 0 {
            return;
        }
        let (m1, n1) = (m0 + rows as i32 - 1, n0 + cols as i32 - 1);
        for cm in (m0 >> self.shift)..=(m1 >> self.shift) {
            for cn in (n0 >> self.shift)..=(n1 >> self.shift) {
                let Some(ci) = self.chunk_index(cm, cn) else { continue };
                let c = &self.chunks[ci];
                let (bm, bn) = (cm << self.shift, cn << self.shift);
                let (g0, g1) = (n0.max(bn), n1.min(bn + self.side - 1));
                for gm in m0.max(bm)..=m1.min(bm + self.side - 1) {
                    let row = ((gm - bm) * self.side) as usize;
                    f((gm - m0) as usize, (g0 - n0) as usize, c, row + (g0 - bn) as usize, (g1 - g0 + 1) as usize);
                }
            }
        }
    }

    /// Bounding box of every allocated chunk, as (m0, n0, rows, cols) in cells.
    pub fn extent_cells(&self) -> Option<(i32, i32, usize, usize)> {
        let first = self.chunks.first()?;
        let (mut a0, mut a1, mut b0, mut b1) = (first.cm, first.cm, first.cn, first.cn);
        for c in &self.chunks {
            a0 = a0.min(c.cm);
            a1 = a1.max(c.cm);
            b0 = b0.min(c.cn);
            b1 = b1.max(c.cn);
        }
        let s = self.side as usize;
        Some((a0 << self.shift, b0 << self.shift, (a1 - a0 + 1) as usize * s, (b1 - b0 + 1) as usize * s))
    }

    /// Bounding box of the cells with a known smoothed height or obstacle
    /// memory, as (m0, n0, rows, cols).
    pub fn known_extent_cells(&self) -> Option<(i32, i32, usize, usize)> {
        let mut bb: Option<(i32, i32, i32, i32)> = None;
        for c in &self.chunks {
            for (l, (&s, &o)) in c.smooth.iter().zip(c.obstacle.iter()).enumerate() {
                if s.is_nan() && o < 0 {
                    continue;
                }
                let m = (c.cm << self.shift) + l as i32 / self.side;
                let n = (c.cn << self.shift) + l as i32 % self.side;
                bb = Some(match bb {
                    None => (m, m, n, n),
                    Some((a0, a1, b0, b1)) => (a0.min(m), a1.max(m), b0.min(n), b1.max(n)),
                });
            }
        }
        bb.map(|(a0, a1, b0, b1)| (a0, b0, (a1 - a0 + 1) as usize, (b1 - b0 + 1) as usize))
    }

    /// Allocates the chunk containing cell (m, n) (benchmarks and tools that
    /// pre-size a map); returns whether it was new.
    pub fn ensure_chunk(&mut self, m: i32, n: i32) -> bool {
        let mut st = GridScanStats::default();
        self.locate_or_alloc(m, n, &mut st);
        st.chunks_allocated > 0
    }

    /// The chunks, for checkpoints.
    pub(crate) fn stored_chunks(&self) -> &[Chunk] {
        &self.chunks
    }

    /// Restores one chunk's stored layers (checkpoint load); derived layers
    /// are rebuilt by [`Self::rebuild_derived`].
    pub(crate) fn restore_chunk(
        &mut self,
        cm: i32,
        cn: i32,
        est: &[f32],
        n_obs: &[u8],
        obstacle: &[i8],
        pending: &[f32],
    ) {
        let mut st = GridScanStats::default();
        let ci = self.chunk_index_or_alloc(cm, cn, &mut st);
        let c = &mut self.chunks[ci];
        c.est.copy_from_slice(est);
        c.n_obs.copy_from_slice(n_obs);
        c.obstacle.copy_from_slice(obstacle);
        c.pending.copy_from_slice(pending);
    }

    /// Recomputes median, sums and smoothed heights of the whole grid from
    /// the stored cell heights, keeping the obstacle memory as stored.
    pub(crate) fn rebuild_derived(&mut self) {
        let zero_blind = self.zero_blind();
        for c in &mut self.chunks {
            c.median.fill(f32::NAN);
            c.seeded.copy_from_slice(&c.est);
            c.num.fill(0.0);
            c.den.fill(0.0);
            c.known.fill(0);
            c.smooth.fill(f32::NAN);
            // All heights unknown: no gradient, or 0 everywhere under `Zero`.
            c.grad.fill(if zero_blind { 0.0 } else { f32::NAN });
            c.flags.fill(0);
        }
        let mut known = Vec::new();
        for (ci, c) in self.chunks.iter().enumerate() {
            for (l, v) in c.est.iter().enumerate() {
                if !v.is_nan() {
                    known.push(CellAt {
                        m: (c.cm << self.shift) + l as i32 / self.side,
                        n: (c.cn << self.shift) + l as i32 % self.side,
                        ci: ci as u32,
                        l: l as u32,
                    });
                }
            }
        }
        let saved: Vec<Box<[i8]>> = self.chunks.iter().map(|c| c.obstacle.clone()).collect();
        // Work in batches so the per-scan lists keep their capacity.
        let batch = self.seeds.capacity().max(1);
        let mut st = GridScanStats::default();
        self.observed.clear();
        for part in known.chunks(batch) {
            self.seeds.clear();
            self.seeds.extend_from_slice(part);
            self.propagate_seeds(&mut st);
        }
        self.seeds.clear();
        for (c, o) in self.chunks.iter_mut().zip(saved) {
            // Chunks allocated by the rebuild's sums have no stored memory.
            c.obstacle.copy_from_slice(&o);
        }
        // Rays are walked only near pending heights (module doc): the
        // restored ones count as set now.
        let pending: Vec<(i32, i32)> = self
            .chunks
            .iter()
            .flat_map(|c| {
                let (shift, side) = (self.shift, self.side);
                c.pending
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| !p.is_nan())
                    .map(move |(l, _)| ((c.cm << shift) + l as i32 / side, (c.cn << shift) + l as i32 % side))
            })
            .collect();
        for (m, n) in pending {
            self.mark_hot(m, n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> ElevationGrid {
        ElevationGrid::new(&GridConfig::default(), &SmoothingConfig::default(), &FlatnessConfig::default(), 401)
    }

    fn scan(g: &mut ElevationGrid, pts: &[(f64, f64, f64)]) -> GridScanStats {
        let mut st = GridScanStats::default();
        g.begin_scan();
        for &(x, y, z) in pts {
            g.add_point(x, y, z, &mut st);
        }
        g.end_scan(None, &mut st);
        st
    }

    /// A uniform value in [0, 1) from a xorshift64 state.
    fn unit_xorshift(x: &mut u64) -> f64 {
        *x ^= *x << 13;
        *x ^= *x >> 7;
        *x ^= *x << 17;
        (*x >> 11) as f64 / (1u64 << 53) as f64
    }

    /// The row kernel gives, cell for cell, what Eq. 13's per-cell form
    /// gives, on a field of floor noise, steps of 1–8 cm, ramps and unknown
    /// cells, for both spans and both blind-area readings.
    #[test]
    fn gradient_group_equals_the_per_cell_gradient() {
        const SIDE: usize = 40;
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || unit_xorshift(&mut x) as f32;
        for field in 0..20 {
            let mut h = vec![0f32; SIDE * SIDE];
            for (l, v) in h.iter_mut().enumerate() {
                let (m, n) = ((l / SIDE) as f32, (l % SIDE) as f32);
                let step = if n > 10.0 + m * 0.3 { 0.01 * (1 + field % 8) as f32 } else { 0.0 };
                let half = if (n - 10.0 - m * 0.3).abs() < 1.0 { -0.5 * step } else { 0.0 };
                *v = step + half + 0.002 * m + 0.004 * (next() - 0.5);
                if next() < 0.15 {
                    *v = f32::NAN;
                }
            }
            for span in [1, 2] {
                for zero_blind in [false, true] {
                    for m in 2..SIDE - 2 {
                        for n0 in (2..SIDE - 2 - GRADIENT_GROUP).step_by(3) {
                            let l = m * SIDE + n0;
                            let group = if zero_blind {
                                gradient_group::<true>(&h, l, SIDE, span, 0.04)
                            } else {
                                gradient_group::<false>(&h, l, SIDE, span, 0.04)
                            };
                            for (i, &g) in group.iter().enumerate() {
                                let at = |di: i32, dj: i32| {
                                    Some(h[((l + i) as isize + (di * SIDE as i32 + dj) as isize) as usize])
                                };
                                let one = if zero_blind {
                                    step_gradient::<true>(span, 0.04, at)
                                } else {
                                    step_gradient::<false>(span, 0.04, at)
                                };
                                assert_eq!(
                                    g.to_bits(),
                                    one.unwrap_or(f32::NAN).to_bits(),
                                    "field {field} span {span} zero {zero_blind} cell {m},{}",
                                    n0 + i
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn height_steps_is_the_clamped_floor() {
        let step = 0.02;
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut values = vec![0.0, -0.0, 0.02, -0.02, -0.01, 0.01, 655.34, -655.34, 655.4, -655.4, 1e9, -1e9];
        values.extend([f64::INFINITY, f64::NEG_INFINITY, f64::NAN, 0.02 * 32767.0, -0.02 * 32767.0]);
        for _ in 0..100_000 {
            // ±700 m, beyond the i16 range of 2 cm steps, with exact multiples now and then.
            let z = (unit_xorshift(&mut x) - 0.5) * 1400.0;
            values.push(z);
            values.push((z / step).round() * step);
        }
        for z in values {
            let direct = (z / step).floor().clamp(f64::from(i16::MIN + 1), f64::from(i16::MAX)) as i16;
            assert_eq!(height_steps(z, step), direct, "z = {z}");
        }
    }

    #[test]
    fn eq8_floor_indexing_and_steps() {
        assert_eq!(cell_index(-0.01, 0.03), Some(-1));
        assert_eq!(cell_index(0.01, 0.03), Some(0));
        assert_eq!(cell_index(-0.03 - 1e-9, 0.03), Some(-2));
        assert_eq!(cell_index(0.061, 0.03), Some(2));
        assert_eq!(cell_index(f64::NAN, 0.03), None);
        assert_eq!(cell_index(1e12, 0.03), None);
        assert_eq!(height_steps(-0.01, 0.02), -1);
        assert_eq!(height_steps(0.039, 0.02), 1);
        assert_eq!(height_steps(0.0, 0.02), 0);
        assert_eq!(height_steps(-1e9, 0.02), i16::MIN + 1, "never the unknown code");
        let g = grid();
        assert_eq!(g.cell_of(-0.01, 0.05), Some((-1, 1)));
    }

    #[test]
    fn fast_cell_index_equals_the_division() {
        let mut s = 0xdead_beefu64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for cell in [0.03, 0.05, 0.1, 0.007, 1.0 / 3.0, 0.25] {
            let inv = 1.0 / cell;
            let check = |v: f64| assert_eq!(cell_index_fast(v, cell, inv), cell_index(v, cell), "{v:e} / {cell}");
            for v in [0.0, -0.0, f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -1e300, 5e-324, -5e-324] {
                check(v);
            }
            for _ in 0..200_000 {
                let r = next();
                // Near cell borders: k·cell and its neighbouring floats.
                let k = (r % 2_000_001) as f64 - 1_000_000.0;
                let b = k * cell;
                check(b);
                check(f64::from_bits(b.to_bits() + 1));
                check(f64::from_bits(b.to_bits().wrapping_sub(1)));
                // Anywhere, at several scales (up to beyond the 2³⁰-cell limit).
                let u = (r >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
                let scale = [1.0, 100.0, 1e4, 1e7, 1e9][(r % 5) as usize];
                check(u * scale);
            }
        }
    }

    #[test]
    fn tracked_cell_index_equals_the_division() {
        let mut s = 0x0bad_cafeu64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let cell = 0.03;
        let inv = 1.0 / cell;
        for _ in 0..2_000 {
            // Rows of cell-sized steps in any direction from anywhere, with
            // the occasional jump, exact borders and off-map values.
            let (mut v, step) = ((next() - 0.5) * 2e3, (next() - 0.5) * 2.0 * cell);
            let mut t = IndexTracker::new();
            for k in 0..200 {
                let x = match k % 50 {
                    17 => (v / cell).round() * cell,
                    31 => v + 1e3 * (next() - 0.5),
                    49 if k == 149 => f64::NAN,
                    _ => v,
                };
                assert_eq!(t.index(x, cell, inv), cell_index(x, cell), "{x:e}");
                v += step;
            }
            assert_eq!(t.index(1e12, cell, inv), None);
        }
    }

    /// Every cell's stored gradient equals Eq. 13 evaluated directly.
    fn assert_gradients_current(g: &ElevationGrid) {
        let (m0, n0, rows, cols) = g.extent_cells().expect("chunks");
        let mut known = 0;
        for m in m0 - 1..=m0 + rows as i32 {
            for n in n0 - 1..=n0 + cols as i32 {
                let stored = g.strip_cell(m, n).and_then(|(_, _, gr)| gr);
                let direct = if g.smoothed_m(m, n).is_some() { g.gradient_m(m, n) } else { None };
                assert_eq!(stored.map(f32::to_bits), direct.map(f32::to_bits), "cell {m},{n}");
                known += usize::from(direct.is_some());
            }
        }
        assert!(known > 100);
    }

    #[test]
    fn stored_gradients_follow_the_smoothed_heights() {
        for span in [1, 2] {
            stored_gradients_follow_the_smoothed_heights_at(&FlatnessConfig {
                gradient_span_cells: span,
                ..FlatnessConfig::default()
            });
        }
    }

    fn stored_gradients_follow_the_smoothed_heights_at(flat: &FlatnessConfig) {
        for blind_area in [BlindAreaPolicy::Interpolate, BlindAreaPolicy::Zero] {
            // Small chunks: many windows cross chunk borders.
            let gc = GridConfig { chunk_cells: 8, ..GridConfig::default() };
            let sm = SmoothingConfig { blind_area, ..SmoothingConfig::default() };
            let mut g = ElevationGrid::new(&gc, &sm, flat, 401);
            let mut s = 99u64;
            let mut rnd = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 10_000) as f64 / 10_000.0
            };
            for k in 0..30 {
                let pts: Vec<_> = (0..300).map(|_| ((rnd() - 0.5) * 1.5, (rnd() - 0.5) * 1.5, rnd() * 0.1)).collect();
                scan(&mut g, &pts);
                if k % 10 == 9 {
                    assert_gradients_current(&g);
                }
            }
            // A chunk appearing next to known ground (the Zero policy reads
            // its cells as 0 from then on).
            g.ensure_chunk(-40, 0);
            g.ensure_chunk(0, 40);
            assert_gradients_current(&g);
            // Rebuilt from a checkpoint.
            let mut back = ElevationGrid::new(&gc, &sm, flat, 401);
            crate::checkpoint::decode_into(&crate::checkpoint::encode(&g), &mut back).unwrap();
            assert_gradients_current(&back);
        }
        // Without Gaussian spill (R = 0) known heights reach a chunk's border
        // with no chunk beyond; under Zero a chunk appearing there is 0
        // ground next to them, which changes their gradients.
        let gc = GridConfig { chunk_cells: 8, ..GridConfig::default() };
        let sm = SmoothingConfig { radius_cells: 0, blind_area: BlindAreaPolicy::Zero, ..SmoothingConfig::default() };
        let mut g = ElevationGrid::new(&gc, &sm, flat, 401);
        let pts: Vec<_> =
            (0..64).map(|k| ((f64::from(k / 8) + 0.5) * 0.03, (f64::from(k % 8) + 0.5) * 0.03, 0.1)).collect();
        scan(&mut g, &pts);
        assert_eq!(g.chunk_count(), 1);
        assert_eq!(g.strip_cell(7, 3).and_then(|c| c.2), Some(0.0));
        for (m, n) in [(8, 0), (0, -1), (-1, -1), (8, 8)] {
            g.ensure_chunk(m, n);
            assert_gradients_current(&g);
        }
        let g_edge = g.strip_cell(7, 3).and_then(|c| c.2).unwrap();
        assert!((g_edge - 0.1).abs() < 1e-6, "{g_edge}");
    }

    #[test]
    fn negative_cells_live_in_their_own_chunks_and_unknown_is_not_zero() {
        let mut g = grid();
        scan(&mut g, &[(-0.01, -0.01, 0.10), (0.01, 0.01, 0.0)]);
        assert!((g.raw_m(-1, -1).unwrap() - 0.10).abs() < 1e-6);
        assert_eq!(g.raw_m(0, 0), Some(0.0));
        assert_eq!(g.raw_m(5, 5), None, "unknown is distinct from 0");
        assert_eq!(g.raw_m(1000, 1000), None);
        assert_eq!(g.obstacle(1000, 1000), -1);
        assert_eq!(g.chunk_count(), 4, "(-1,-1), (0,0) and the sums' spill into (-1,0), (0,-1)");
    }

    #[test]
    fn height_band_is_enforced() {
        let mut g = grid();
        let mut st = GridScanStats::default();
        g.begin_scan();
        assert!(!g.add_point(0.0, 0.0, 3.5, &mut st));
        assert!(!g.add_point(0.0, 0.0, -2.5, &mut st));
        assert!(!g.add_point(0.0, 0.0, f64::NAN, &mut st));
        assert!(g.add_point(0.0, 0.0, 0.0, &mut st));
        g.end_scan(None, &mut st);
    }

    #[test]
    fn points_in_a_cell_average_or_keep_the_top() {
        let mut g = grid();
        // One surface: mean.
        scan(&mut g, &[(0.01, 0.01, 0.00), (0.02, 0.01, 0.01)]);
        assert!((g.raw_m(0, 0).unwrap() - 0.005).abs() < 1e-6);
        // A face inside a cell (spread > 4 cm): the top, and it replaces.
        scan(&mut g, &[(0.31, 0.01, 0.00), (0.32, 0.01, 0.10)]);
        assert!((g.raw_m(10, 0).unwrap() - 0.10).abs() < 1e-6);
        // Consistent re-observations average.
        for _ in 0..3 {
            scan(&mut g, &[(0.01, 0.01, 0.015)]);
        }
        let v = g.raw_m(0, 0).unwrap();
        assert!(v > 0.01 && v < 0.015, "{v}");
    }

    /// A flat patch of floor at z = 0 around the origin, one point per cell.
    fn floor_patch(g: &mut ElevationGrid, cells: i32, z: impl Fn(i32, i32) -> f64) {
        let mut pts = Vec::new();
        for m in -cells..cells {
            for n in -cells..cells {
                pts.push(((f64::from(m) + 0.5) * 0.03, (f64::from(n) + 0.5) * 0.03, z(m, n)));
            }
        }
        // Several "scans" so each stays within the per-scan capacity.
        for part in pts.chunks(400) {
            scan(g, part);
        }
    }

    /// A floor (z = 0) with a 1 m block on cells m ≥ 5: each cell observed
    /// once at its centre.
    fn floor_at_a_block(g: &mut ElevationGrid) {
        let mut pts = Vec::new();
        for m in 0..10 {
            for n in 0..10 {
                let z = if m >= 5 { 1.0 } else { 0.0 };
                pts.push(((m as f64 + 0.5) * 0.03, (n as f64 + 0.5) * 0.03, z));
            }
        }
        scan(g, &pts);
    }

    #[test]
    fn edge_keeping_holds_observed_cells_near_their_own_height_and_still_fills_holes() {
        // Eq. 12 as the paper has it: the floor cell at the block's foot takes
        // a share of the block's height (the Gaussian's neighbour weights).
        let mut plain = grid();
        floor_at_a_block(&mut plain);
        let foot = plain.smoothed_m(4, 5).unwrap();
        assert!(foot > 0.03, "the foot of the block at {foot} m: no blur to keep out");
        // With edge keeping at 3 cm it stays within 3 cm of its observed 0.
        let sm = SmoothingConfig { keep_observed_m: 0.03, ..SmoothingConfig::default() };
        let mut kept = ElevationGrid::new(&GridConfig::default(), &sm, &FlatnessConfig::default(), 401);
        floor_at_a_block(&mut kept);
        let foot = kept.smoothed_m(4, 5).unwrap();
        assert!(foot.abs() <= 0.03 + 1e-6, "{foot}");
        let top = kept.smoothed_m(5, 5).unwrap();
        assert!((top - 1.0).abs() <= 0.03 + 1e-6, "{top}");
        // The step is still a step: the gradient between them sees it whole.
        assert!(kept.gradient_m(4, 5).unwrap() > 0.9);
        // Unobserved cells are filled as before (nothing to keep them near).
        scan(&mut kept, &[(0.015, 0.5, 0.10), (0.075, 0.5, 0.20)]);
        let gap = kept.smoothed_m(1, 16).expect("gap filled");
        assert!((gap - 0.15).abs() < 1e-6, "{gap}");
    }

    #[test]
    fn smoothing_fills_a_one_cell_gap_between_two_known_cells() {
        let mut g = grid();
        scan(&mut g, &[(0.015, 0.015, 0.10), (0.075, 0.015, 0.20)]);
        // Cell m = 1 between them was never observed.
        assert_eq!(g.raw_m(1, 0), None);
        let filled = g.smoothed_m(1, 0).expect("gap filled");
        assert!((filled - 0.15).abs() < 1e-6, "{filled}");
        // Farther away than R from both: stays unknown (min_known_for_fill = 2).
        assert_eq!(g.smoothed_m(5, 0), None);
        assert_eq!(g.smoothed_m(1, 3), None, "only one known cell within R: not filled");
    }

    #[test]
    fn incremental_sums_match_a_direct_evaluation() {
        use crate::smoothing::{gaussian_direct, median_in_place};
        // Exact (ε = 0) and with the default ε = 1 mm: every smoothed height
        // within 2ε of Eq. 12 evaluated directly on the exact medians.
        for eps in [0.0, 0.001] {
            let sm = SmoothingConfig { propagate_epsilon_m: eps, ..SmoothingConfig::default() };
            let mut g = ElevationGrid::new(&GridConfig::default(), &sm, &FlatnessConfig::default(), 401);
            let mut s = 12345u64;
            let mut rnd = || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 1000) as f64 / 1000.0
            };
            for _ in 0..12 {
                let mut pts = Vec::new();
                for _ in 0..300 {
                    let (m, n) = ((rnd() * 40.0) as i32 - 20, (rnd() * 40.0) as i32 - 20);
                    pts.push(((f64::from(m) + 0.5) * 0.03, (f64::from(n) + 0.5) * 0.03, rnd() * 0.03));
                }
                scan(&mut g, &pts);
            }
            let (m0, n0, side) = (-26, -26, 52usize);
            let mut med = vec![f32::NAN; side * side];
            for a in 1..side - 1 {
                for b in 1..side - 1 {
                    let (m, n) = (m0 + a as i32, n0 + b as i32);
                    if g.raw_m(m, n).is_none() {
                        continue;
                    }
                    let mut v: Vec<f32> = (-1..=1)
                        .flat_map(|i| (-1..=1).map(move |j| (i, j)))
                        .filter_map(|(i, j)| g.raw_m(m + i, n + j))
                        .collect();
                    med[a * side + b] = median_in_place(&mut v).unwrap();
                    if eps == 0.0 {
                        let (ci, l) = g.locate(m, n).unwrap();
                        assert_eq!(g.chunks[ci].median[l], med[a * side + b]);
                    }
                }
            }
            let kernel = GaussianKernel::new(&sm);
            let mut checked = 0;
            for a in 3..side - 3 {
                for b in 3..side - 3 {
                    let (direct, known) = gaussian_direct(&kernel, &med, side, a, b);
                    let own = !med[a * side + b].is_nan();
                    let expect = if own || known >= 2 { direct } else { None };
                    match (expect, g.smoothed_m(m0 + a as i32, n0 + b as i32)) {
                        (Some(e), Some(v)) => {
                            assert!((e as f32 - v).abs() <= 2.0 * eps as f32 + 1e-5, "ε {eps}: {e} vs {v}")
                        }
                        (None, None) => {}
                        other => panic!("ε {eps}, cell {a},{b}: {other:?}"),
                    }
                    checked += 1;
                }
            }
            assert!(checked > 1000);
        }
    }

    #[test]
    fn a_5cm_step_is_an_obstacle_and_a_3cm_step_is_not() {
        for (step, expect) in [(0.05, true), (0.03, false)] {
            let mut g = grid();
            floor_patch(&mut g, 12, |m, _| if m >= 0 { step } else { 0.0 });
            let at_edge = (g.obstacle(-1, 0), g.obstacle(0, 0));
            if expect {
                assert!(at_edge.0 >= 1 && at_edge.1 >= 1, "{step}: {at_edge:?}");
            } else {
                assert_eq!(at_edge, (0, 0), "{step}");
            }
            // Away from the step the floor is free.
            assert_eq!(g.obstacle(-6, 0), 0);
            assert_eq!(g.obstacle(6, 0), 0);
        }
    }

    /// A step whose edge row was never observed (its beams were the filter's
    /// mixed pixels) is a hole that Eq. 12 fills half-way: neighbours then
    /// differ by half the step. docs/system.md §9's worked values: a 5 cm
    /// step with k = 3 reads 2.5 cm across each half with Eq. 13's 8
    /// neighbours (below the 4 cm threshold), and the whole step with
    /// `gradient_span_cells` 2; a 3 cm step stays below 4 cm at either span.
    #[test]
    fn a_5cm_step_behind_an_unobserved_edge_row_needs_the_two_cell_span() {
        let with_span = |span: u32, step: f64| {
            let flat = FlatnessConfig { gradient_span_cells: span, ..FlatnessConfig::default() };
            let mut g = ElevationGrid::new(&GridConfig::default(), &SmoothingConfig::default(), &flat, 401);
            let mut pts = Vec::new();
            for m in -12..12 {
                for n in -12..12 {
                    if m != 0 {
                        pts.push((
                            (f64::from(m) + 0.5) * 0.03,
                            (f64::from(n) + 0.5) * 0.03,
                            if m > 0 { step } else { 0.0 },
                        ));
                    }
                }
            }
            for part in pts.chunks(400) {
                scan(&mut g, part);
            }
            let half = g.smoothed_m(0, 0).unwrap();
            assert!((half - step as f32 / 2.0).abs() < 0.005, "the hole is filled half-way: {half}");
            g
        };
        let narrow = with_span(1, 0.05);
        let g = narrow.gradient_m(-1, 0).unwrap();
        assert!(g < 0.04, "span 1: {g}");
        assert_eq!((narrow.obstacle(-1, 0), narrow.obstacle(0, 0), narrow.obstacle(1, 0)), (0, 0, 0));
        let wide = with_span(2, 0.05);
        // The foot of the step on each side and the cell it runs through.
        for m in [-1, 0, 1] {
            let g = wide.gradient_m(m, 0).unwrap();
            assert!(g > 0.045 && wide.obstacle(m, 0) >= 1, "span 2, cell {m}: {g}");
        }
        // Away from the step the floor stays free.
        assert_eq!((wide.obstacle(-6, 0), wide.obstacle(6, 0)), (0, 0));
        let low = with_span(2, 0.03);
        for m in [-1, 0, 1] {
            assert!(low.gradient_m(m, 0).unwrap() < 0.035);
            assert_eq!(low.obstacle(m, 0), 0);
        }
    }

    /// A lone raised cell is no step spread over two cells: the two-cell span
    /// marks the cells next to it, as Eq. 13 does, and none two away.
    #[test]
    fn a_spike_marks_no_more_cells_with_the_two_cell_span() {
        for span in [1, 2] {
            let flat = FlatnessConfig { gradient_span_cells: span, ..FlatnessConfig::default() };
            let smooth = SmoothingConfig { median_radius_cells: 0, ..SmoothingConfig::default() };
            let mut g = ElevationGrid::new(&GridConfig::default(), &smooth, &flat, 401);
            floor_patch(&mut g, 12, |m, n| if (m, n) == (0, 0) { 0.3 } else { 0.0 });
            let marked: Vec<(i32, i32)> =
                (-4..=4).flat_map(|m| (-4..=4).map(move |n| (m, n))).filter(|&(m, n)| g.obstacle(m, n) >= 1).collect();
            assert_eq!(marked.len(), 9, "span {span}: {marked:?}");
            assert!(marked.iter().all(|&(m, n)| m.abs() <= 1 && n.abs() <= 1), "span {span}: {marked:?}");
        }
    }

    /// One scan of beams from the scanner centre `origin` to `pts`.
    fn beams(g: &mut ElevationGrid, origin: [f64; 3], pts: &[(f64, f64, f64)]) -> GridScanStats {
        let mut st = GridScanStats::default();
        g.begin_scan();
        for &(x, y, z) in pts {
            let d = [x - origin[0], y - origin[1], z - origin[2]];
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            g.add_beam_cell([x, y, z], [d[0] / r, d[1] / r, d[2] / r], r, &mut st);
        }
        g.end_scan(None, &mut st);
        st
    }

    /// The 20 cm object of 4 × 4 cells at cells (0..4, 0..4) on a floor.
    fn object_on_floor(g: &mut ElevationGrid) -> Vec<(f64, f64, f64)> {
        floor_patch(g, 10, |_, _| 0.0);
        let obj: Vec<_> = (0..4)
            .flat_map(|m| (0..4).map(move |n| ((f64::from(m) + 0.5) * 0.03, (f64::from(n) + 0.5) * 0.03, 0.2)))
            .collect();
        scan(g, &obj);
        assert!(g.obstacle(0, 0) >= 1 && g.obstacle(-1, 0) >= 1);
        obj
    }

    #[test]
    fn floor_seen_through_after_an_obstacle_left_frees_the_cells() {
        let mut g = grid();
        object_on_floor(&mut g);
        // The object leaves: a scanner 0.6 m up, 1 m before it, sees the floor
        // in its cells and beyond them, so its rays cross the cells low.
        let floor: Vec<_> = (0..20)
            .flat_map(|k| (0..8).map(move |n| (0.005 + f64::from(k) * 0.015, (f64::from(n) + 0.5) * 0.015, 0.0)))
            .collect();
        let st = beams(&mut g, [-1.0, 0.06, 0.6], &floor);
        assert_eq!(st.lowered_on_free_space, 16, "{st:?}");
        for m in -2..6 {
            for n in -2..6 {
                assert_eq!(g.obstacle(m, n), 0, "cell {m},{n}");
                assert!(g.raw_m(m, n).unwrap().abs() < 0.01, "cell {m},{n}: {:?}", g.raw_m(m, n));
            }
        }
    }

    #[test]
    fn a_lower_point_without_free_space_evidence_does_not_lower_a_cell() {
        // A wall's base and the floor right at it land in the wall's cell:
        // points alone, and rays that end in the cell, keep its top.
        let mut g = grid();
        object_on_floor(&mut g);
        let base: Vec<_> = (0..4).map(|n| (0.015, (f64::from(n) + 0.5) * 0.03, 0.02)).collect();
        let st = scan(&mut g, &base);
        assert_eq!((st.lowering_deferred, st.replaced_cells), (4, 0), "{st:?}");
        // Rays ending in the cell (the wall's face at its base) prove nothing either.
        let st = beams(&mut g, [-1.0, 0.06, 0.6], &base);
        assert_eq!((st.lowering_deferred, st.lowered_on_free_space), (4, 0), "{st:?}");
        for n in 0..4 {
            assert!((g.raw_m(0, n).unwrap() - 0.2).abs() < 1e-6, "cell 0,{n}");
            assert!(g.obstacle(-1, n) >= 1, "the object's edge is still an obstacle");
        }
    }

    #[test]
    fn a_ray_over_the_top_or_a_higher_point_is_no_free_space_evidence() {
        let mut g = grid();
        object_on_floor(&mut g);
        let base: Vec<_> = (0..4).map(|n| (0.015, (f64::from(n) + 0.5) * 0.03, 0.0)).collect();
        scan(&mut g, &base);
        // Rays passing above the 20 cm top to points beyond: no evidence.
        let far: Vec<_> = (0..4).map(|n| (0.4, (f64::from(n) + 0.5) * 0.03, 0.0)).collect();
        let st = beams(&mut g, [-1.0, 0.06, 0.35], &far);
        assert_eq!(st.lowered_on_free_space, 0, "{st:?}");
        assert!((g.raw_m(0, 0).unwrap() - 0.2).abs() < 1e-6);
        // A higher point is taken at once (something now stands there).
        let st = scan(&mut g, &[(0.015, 0.015, 0.5)]);
        assert_eq!(st.replaced_cells, 1);
        assert!((g.raw_m(0, 0).unwrap() - 0.5).abs() < 1e-6);
        // A ray crossing it at ~31 cm (ending on something 28 cm high just
        // beyond) sends it back to the 20 cm it stood at before the raise.
        let st = beams(&mut g, [-1.0, 0.015, 0.6], &[(0.1, 0.015, 0.28)]);
        assert_eq!(st.lowered_on_free_space, 1, "{st:?}");
        assert!((g.raw_m(0, 0).unwrap() - 0.2).abs() < 1e-6, "{:?}", g.raw_m(0, 0));
        // Raised again; a ray crossing at 2 cm contradicts the 20 cm too: no
        // lowering, and the floor seen next (with a ray crossing low) wins.
        scan(&mut g, &[(0.015, 0.015, 0.5)]);
        let st = beams(&mut g, [-1.0, 0.015, 0.6], &[(0.05, 0.015, 0.0)]);
        assert_eq!(st.lowered_on_free_space, 0, "{st:?}");
        assert!((g.raw_m(0, 0).unwrap() - 0.5).abs() < 1e-6);
        let st = beams(&mut g, [-1.0, 0.015, 0.6], &[(0.015, 0.015, 0.0), (0.05, 0.015, 0.0)]);
        assert_eq!(st.lowered_on_free_space, 1, "{st:?}");
        assert!(g.raw_m(0, 0).unwrap().abs() < 1e-6, "{:?}", g.raw_m(0, 0));
    }

    #[test]
    fn a_checkpoint_keeps_the_pending_heights_so_a_restart_still_clears_a_left_obstacle() {
        let mut live = grid();
        object_on_floor(&mut live);
        // The object left: the floor is seen in its 16 cells (pending, for
        // want of free-space evidence), then the mapper restarts.
        let floor_in: Vec<_> = (0..4)
            .flat_map(|m| (0..4).map(move |n| ((f64::from(m) + 0.5) * 0.03, (f64::from(n) + 0.5) * 0.03, 0.0)))
            .collect();
        assert_eq!(scan(&mut live, &floor_in).lowering_deferred, 16);
        let mut restored = grid();
        crate::checkpoint::decode_into(&crate::checkpoint::encode(&live), &mut restored).unwrap();
        // Rays from a scanner 0.6 m up, 1 m before it, to the floor just
        // beyond the object cross its cells low: free space. Only the
        // pending heights say what to lower them to.
        let beyond: Vec<_> = (0..4)
            .flat_map(|k| (0..4).map(move |n| (0.13 + f64::from(k) * 0.02, (f64::from(n) + 0.5) * 0.03, 0.0)))
            .collect();
        let origin = [-1.0, 0.06, 0.6];
        let lowered_live = beams(&mut live, origin, &beyond).lowered_on_free_space;
        let lowered_restored = beams(&mut restored, origin, &beyond).lowered_on_free_space;
        assert!(lowered_live >= 8, "{lowered_live}");
        assert_eq!(lowered_restored, lowered_live);
        for m in -2..8 {
            for n in -2..6 {
                assert_eq!(restored.raw_m(m, n), live.raw_m(m, n), "cell {m},{n}");
                assert_eq!(restored.obstacle(m, n), live.obstacle(m, n), "cell {m},{n}");
            }
        }
    }

    #[test]
    fn free_space_cells_zero_never_lowers() {
        let cfg = GridConfig { free_space_cells: 0, ..GridConfig::default() };
        let mut g = ElevationGrid::new(&cfg, &SmoothingConfig::default(), &FlatnessConfig::default(), 401);
        object_on_floor(&mut g);
        let floor: Vec<_> = (0..20).map(|k| (0.005 + f64::from(k) * 0.015, 0.015, 0.0)).collect();
        let st = beams(&mut g, [-1.0, 0.015, 0.6], &floor);
        assert_eq!(st.lowered_on_free_space, 0);
        assert!((g.raw_m(0, 0).unwrap() - 0.2).abs() < 1e-6);
    }

    #[test]
    fn forgetting_only_touches_the_square() {
        let mut g = grid();
        g.set_obstacle(0, 0, 3);
        g.set_obstacle(200, 0, 3);
        g.set_obstacle(-149, 150, 1);
        g.set_obstacle(-150, 149, 1);
        g.set_obstacle(5, 5, 0);
        assert_eq!(g.forget_square(0, 0, 300), 2);
        assert_eq!(g.obstacle(0, 0), 2);
        assert_eq!(g.obstacle(200, 0), 3);
        assert_eq!(g.obstacle(-150, 149), 0, "the square's corner fades to free");
        assert_eq!(g.obstacle(-149, 150), 1, "n = 150 is outside the square −150..149");
        assert_eq!(g.obstacle(5, 5), 0);
    }

    #[test]
    fn degraded_defers_far_cells_and_catches_up() {
        let mut g = grid();
        let near = Some(NearFilter { x_m: 0.0, y_m: 0.0, radius_m: 1.0 });
        let mut st = GridScanStats::default();
        g.begin_scan();
        g.add_point(0.3, 0.0, 0.1, &mut st);
        g.add_point(3.0, 0.0, 0.1, &mut st);
        g.end_scan(near, &mut st);
        assert_eq!(st.deferred_cells, 1);
        assert!(g.smoothed_m(10, 0).is_some());
        assert!(g.smoothed_m(100, 0).is_none(), "deferred");
        assert!(g.raw_m(100, 0).is_some(), "but its height is kept");
        let mut st = GridScanStats::default();
        g.begin_scan();
        g.end_scan(None, &mut st);
        assert_eq!(st.backlog_done, 1);
        assert!(g.smoothed_m(100, 0).is_some());
    }
}
