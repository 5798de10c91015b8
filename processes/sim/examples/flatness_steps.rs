//! How completely the outline of each obstacle is marked (docs/system.md §9,
//! Eq. 13–14), over 5 seeds of the obstacle course, for Eq. 13's reach
//! (`flatness.gradient_span_cells`: 1 = the paper's 8 neighbours, 2 = also
//! across a step spread over two cells) and edge keeping
//! (`smoothing.keep_observed_m`), with the false obstacles on open floor of
//! every moving world next to it.
//! `cargo run --release -p tilt3d-sim --example flatness_steps`
//!
//! Columns per setting: for the 3, 5, 8 and 20 cm boxes the edge cells
//! marked over those observed (cells within one cell of the footprint's
//! outline, `metrics.json` `edge_cells_*`), summed over the seeds; in how
//! many seeds the 3 cm box had any cell marked; the mean false-floor rate of
//! the obstacle course, the rotating table and the wall corner. Runs use both
//! cores.

use tilt3d_config::RobotConfig;
use tilt3d_sim::Scenario;
use tilt3d_sim::metrics::Metrics;
use tilt3d_sim::offline::{OfflineOptions, run_offline, run_on_two_cores};

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];
const WORLDS: [&str; 3] = ["obstacle-course", "rotating-table", "wall-corner"];
/// The obstacle course's box heights, cm, in the table's column order.
const BOX_HEIGHTS_CM: [f64; 4] = [3.0, 5.0, 8.0, 20.0];

fn settings() -> Vec<(String, RobotConfig)> {
    let mut v = Vec::new();
    for span in [1, 2] {
        for keep in [0.0, 0.01] {
            let mut robot = RobotConfig::default();
            robot.flatness.gradient_span_cells = span;
            robot.smoothing.keep_observed_m = keep;
            v.push((format!("span {span}, keep_observed {keep} m"), robot));
        }
    }
    v
}

/// Totals over the seeds of one world and setting.
#[derive(Default, Clone)]
struct Score {
    /// (edge cells marked, edge cells observed) per entry of `BOX_HEIGHTS_CM`.
    edges: [(usize, usize); 4],
    box_3cm_marked_seeds: u32,
    false_floor: f64,
    runs: u32,
}

impl Score {
    fn add(&mut self, m: &Metrics) {
        for o in m.objects.iter().filter(|o| o.kind == "box") {
            if let Some(k) = BOX_HEIGHTS_CM.iter().position(|&h| (h - o.height_cm).abs() < 0.01) {
                self.edges[k].0 += o.edge_cells_marked;
                self.edges[k].1 += o.edge_cells_observed;
                if k == 0 && o.marked {
                    self.box_3cm_marked_seeds += 1;
                }
            }
        }
        self.false_floor += m.false_obstacle_rate_open_floor.unwrap_or(0.0);
        self.runs += 1;
    }
}

fn run(world: &str, robot: &RobotConfig) -> anyhow::Result<Score> {
    let scenario = Scenario::bundled(world).ok_or_else(|| anyhow::anyhow!("{world} is not bundled"))?;
    let mut score = Score::default();
    let out = tempfile::tempdir()?;
    for seed in SEEDS {
        let mut s = scenario.clone();
        s.seed = seed;
        let opts =
            OfflineOptions { out_dir: out.path().join(format!("s{seed}")), robot: robot.clone(), write_png: false };
        score.add(&run_offline(&s, &opts)?.metrics);
    }
    Ok(score)
}

fn main() -> anyhow::Result<()> {
    let kinds = settings();
    let jobs: Vec<(usize, usize)> = (0..kinds.len()).flat_map(|k| (0..WORLDS.len()).map(move |w| (k, w))).collect();
    let results = run_on_two_cores(jobs.len(), |i| {
        let (k, w) = jobs[i];
        (k, w, run(WORLDS[w], &kinds[k].1))
    });
    println!("seeds {SEEDS:?}; edge cells marked / observed, summed over the seeds");
    println!(
        "| setting | 3 cm box | 5 cm box | 8 cm box | 20 cm box | seeds with the 3 cm box marked | false floor: course / table / corner |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut row: Option<(usize, Score, Vec<f64>)> = None;
    let flush = |row: &Option<(usize, Score, Vec<f64>)>| {
        if let Some((k, course, floors)) = row {
            let edges: Vec<String> = course
                .edges
                .iter()
                .map(|&(a, n)| format!("{a}/{n} ({:.0} %)", 100.0 * a as f64 / n.max(1) as f64))
                .collect();
            let floors: Vec<String> = floors.iter().map(|f| format!("{:.3} %", 100.0 * f)).collect();
            println!(
                "| {} | {} | {}/{} | {} |",
                kinds[*k].0,
                edges.join(" | "),
                course.box_3cm_marked_seeds,
                course.runs,
                floors.join(" / ")
            );
        }
    };
    for (k, w, r) in results {
        let r = r?;
        if row.as_ref().is_some_and(|(rk, _, _)| *rk != k) {
            flush(&row);
            row = None;
        }
        let entry = row.get_or_insert_with(|| (k, Score::default(), Vec::new()));
        if WORLDS[w] == "obstacle-course" {
            entry.1 = r.clone();
        }
        entry.2.push(r.false_floor / f64::from(r.runs.max(1)));
    }
    flush(&row);
    Ok(())
}
