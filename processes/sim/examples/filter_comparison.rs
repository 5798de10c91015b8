//! The two beam filters side by side on the bundled worlds, scored against
//! the simulator's ground truth: the paper's DAF (`filter.kind = "daf"`,
//! Eq. 9–11) and the edge-aware filter (`"edge-aware"`, tilt3d-mapper's
//! `edge_filter`), over 5 seeds each, still (mixed-pixel-edge at three beam
//! jitters) and moving (rotating table, obstacle course, wall corner).
//! `cargo run --release -p tilt3d-sim --example filter_comparison`
//!
//! With `-- --frontier`: the edge-aware filter's frontier in motion instead,
//! mixed rejected against clean lost on the three moving worlds over its two
//! thresholds (`allowance_sigmas`: how far off a fit is off its surface;
//! `jump_sigmas`: how large a step between adjacent beams is an edge), and
//! with the outlier test (`outlier_factor`) at four settings.
//!
//! Columns: mixed pixels rejected, clean beams lost, pulse noise rejected,
//! and the experiments' outcome: obstacles ≥ 5 cm marked / 3 cm box marked,
//! false obstacles on open floor, elevation RMSE. Runs use both cores.

use tilt3d_config::{FilterKind, RobotConfig};
use tilt3d_sim::Scenario;
use tilt3d_sim::metrics::Metrics;
use tilt3d_sim::offline::{OfflineOptions, run_offline, run_on_two_cores};

const SEEDS: [u64; 5] = [1, 2, 3, 4, 5];

/// One world: a bundled scenario, optionally with another beam jitter.
struct World {
    label: String,
    scenario: Scenario,
}

fn worlds() -> anyhow::Result<Vec<World>> {
    let bundled = |n: &str| Scenario::bundled(n).ok_or_else(|| anyhow::anyhow!("{n} is not bundled"));
    let mut v = Vec::new();
    for jitter in [0.05, 0.1, 0.3] {
        let mut s = bundled("mixed-pixel-edge")?;
        s.scanner.beam_jitter_deg = jitter;
        v.push(World { label: format!("edge, still, jitter {jitter}°"), scenario: s });
    }
    for (n, label) in [
        ("rotating-table", "rotating table (pan)"),
        ("obstacle-course", "obstacle course (driving)"),
        ("wall-corner", "wall corner (nodding)"),
    ] {
        v.push(World { label: label.to_string(), scenario: bundled(n)? });
    }
    Ok(v)
}

/// Totals over the seeds of one world and filter.
#[derive(Default)]
struct Score {
    mixed: u64,
    mixed_rejected: f64,
    clean: u64,
    clean_lost: f64,
    pulse: u64,
    pulse_rejected: f64,
    obstacles_5cm: (u32, u32),
    box_3cm_marked: u32,
    false_floor: f64,
    rmse_cm: f64,
    runs: u32,
}

impl Score {
    fn add(&mut self, m: &Metrics) {
        self.mixed += m.mixed_pixel_beams;
        self.mixed_rejected += m.mixed_pixel_rejection_rate.unwrap_or(0.0) * m.mixed_pixel_beams as f64;
        self.clean += m.clean_beams_with_range;
        self.clean_lost += m.clean_beam_loss_rate.unwrap_or(0.0) * m.clean_beams_with_range as f64;
        self.pulse += m.pulse_noise_beams;
        self.pulse_rejected += m.pulse_noise_rejection_rate.unwrap_or(0.0) * m.pulse_noise_beams as f64;
        for o in &m.objects {
            if o.height_cm >= 5.0 {
                self.obstacles_5cm.1 += 1;
                self.obstacles_5cm.0 += u32::from(o.marked);
            } else if o.height_cm <= 3.0 && o.marked {
                self.box_3cm_marked += 1;
            }
        }
        self.false_floor += m.false_obstacle_rate_open_floor.unwrap_or(0.0);
        self.rmse_cm += m.elevation_rmse_cm.unwrap_or(0.0);
        self.runs += 1;
    }

    fn row(&self, label: &str, filter: &str) -> String {
        let pct = |a: f64, n: u64| if n == 0 { "n/a".to_string() } else { format!("{:.2} %", 100.0 * a / n as f64) };
        format!(
            "| {label} | {filter} | {} of {} | {} | {} of {} | {}/{} | {} | {:.3} % | {:.2} |",
            pct(self.mixed_rejected, self.mixed),
            self.mixed,
            pct(self.clean_lost, self.clean),
            pct(self.pulse_rejected, self.pulse),
            self.pulse,
            self.obstacles_5cm.0,
            self.obstacles_5cm.1,
            self.box_3cm_marked,
            100.0 * self.false_floor / f64::from(self.runs.max(1)),
            self.rmse_cm / f64::from(self.runs.max(1)),
        )
    }
}

fn run(world: &World, robot: &RobotConfig) -> anyhow::Result<Score> {
    let mut score = Score::default();
    let out = tempfile::tempdir()?;
    for seed in SEEDS {
        let mut s = world.scenario.clone();
        s.seed = seed;
        let opts =
            OfflineOptions { out_dir: out.path().join(format!("s{seed}")), robot: robot.clone(), write_png: false };
        score.add(&run_offline(&s, &opts)?.metrics);
    }
    Ok(score)
}

/// The filter settings a run compares: a label and the robot config.
fn settings(frontier: bool) -> Vec<(String, RobotConfig)> {
    let with = |kind: FilterKind| {
        let mut robot = RobotConfig::default();
        robot.filter.kind = kind;
        robot
    };
    if !frontier {
        return vec![("daf".into(), with(FilterKind::Daf)), ("edge-aware".into(), with(FilterKind::EdgeAware))];
    }
    let mut v = Vec::new();
    for jump in [3.0, 6.0] {
        for allowance in [1.0, 1.5, 2.0, 3.0] {
            let mut robot = with(FilterKind::EdgeAware);
            robot.filter.edge_aware.jump_sigmas = jump;
            robot.filter.edge_aware.allowance_sigmas = allowance;
            v.push((format!("edge-aware, jump {jump}σ, allowance {allowance}σ"), robot));
        }
    }
    for outlier in [1.25, 1.5, 2.0, 3.0] {
        let mut robot = with(FilterKind::EdgeAware);
        robot.filter.edge_aware.outlier_factor = outlier;
        v.push((format!("edge-aware, outlier test {outlier} allowances"), robot));
    }
    v
}

fn main() -> anyhow::Result<()> {
    let frontier = std::env::args().any(|a| a == "--frontier");
    let mut worlds = worlds()?;
    if frontier {
        // The moving ones.
        worlds.retain(|w| !w.label.contains("still"));
    }
    let kinds = settings(frontier);
    let jobs: Vec<(usize, usize)> = (0..worlds.len()).flat_map(|w| (0..kinds.len()).map(move |k| (w, k))).collect();
    let results = run_on_two_cores(jobs.len(), |i| {
        let (w, k) = jobs[i];
        (w, k, run(&worlds[w], &kinds[k].1))
    });
    println!("seeds {SEEDS:?} per row");
    println!(
        "| world | filter | mixed rejected | clean lost | pulse rejected | obstacles ≥ 5 cm marked | 3 cm box marked | false floor | RMSE cm |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (w, k, r) in results {
        println!("{}", r?.row(&worlds[w].label, &kinds[k].0));
    }
    Ok(())
}
