//! `tilt3d-replay`: a recording of the live group, or a real scanner log,
//! through the DAF and the mapping core.
//!
//! ```text
//! tilt3d-replay FILE.mcap [--out DIR] [--config robot.toml]
//! tilt3d-replay --3dtk PATH/scanNNN --out DIR [--config robot.toml]
//! tilt3d-replay --carmen FILE.log.gz --out DIR [--config robot.toml] [--scanner-height-m H]
//! ```

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use tilt3d_config::RobotConfig;
use tilt3d_replay::carmen::CarmenOptions;
use tilt3d_replay::mcap::McapOptions;
use tilt3d_replay::tdtk::TdtkOptions;
use tilt3d_replay::{Progress, ReplaySummary};

/// Replay a tilt3d MCAP recording, or a real scanner log, through the tilt3d
/// DAF and mapping core.
///
/// A recording is re-run deterministically with its recorded configuration
/// (or --config) and compared with the map tiles the live mapper published
/// (replay.json: matches_recording, differing cells); DIR also gets
/// replay.mcap (the replay's tiles and verdicts on the raw channels).
///
/// Writes into DIR: the map export (elevation.npy, obstacle.npy, meta.json;
/// world frame x forward, y left, z up), the per-beam decisions
/// (beams_seq.npy, beams_range_cm.npy, beams_decision.npy), robot_path.npy,
/// map.png, points.ply (world points; green = accepted by the DAF, red =
/// rejected) and replay.json (what was run, with which imposed settings).
#[derive(Debug, Parser)]
#[command(name = "tilt3d-replay", version)]
#[command(group(clap::ArgGroup::new("log").required(true).args(["recording", "mcap", "tdtk", "carmen"])))]
struct Args {
    /// A tilt3d MCAP recording (`tilt3d-viz --record`), replayed with the
    /// recorded configuration unless --config is given.
    #[arg(value_name = "FILE.mcap")]
    recording: Option<PathBuf>,
    /// The same as the positional FILE.mcap.
    #[arg(long, value_name = "FILE.mcap")]
    mcap: Option<PathBuf>,
    /// Do not write replay.mcap (recordings only).
    #[arg(long)]
    no_mcap: bool,
    /// Instead of replaying, write the recording as a rosbag2 bag into DIR
    /// (metadata.yaml + one MCAP file: ros2msg schemas, CDR messages, the
    /// ROS 2 topics of docs/ros2.md) for `ros2 bag play DIR`. DIR is
    /// replaced whole, atomically.
    #[arg(long, value_name = "DIR")]
    rosbag2: Option<PathBuf>,
    /// A 3DTK nodding-LMS scan: PATH/scanNNN (reads scanNNN_ranges_cm.txt and
    /// the last line of scanNNN.frames, else scanNNN.pose). The mount is set
    /// to the scanner on the tilt axis (d0 = d1 = d2 = 0).
    #[arg(long = "3dtk", value_name = "PATH/scanNNN")]
    tdtk: Option<PathBuf>,
    /// A 2-D CARMEN log (FLASER lines; gzip or plain), mapped as a horizontal
    /// scan plane at the scanner height; unseen cells are ground (blind-area
    /// policy "zero"), hole filling is off, beams mark the cells they
    /// crossed as judged.
    #[arg(long, value_name = "FILE")]
    carmen: Option<PathBuf>,
    /// Output directory (created if missing); for a recording the default
    /// is FILE.replay/ beside it.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Robot configuration (TOML); default: the recording's, else the
    /// built-in defaults.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// 3DTK: top of the map's height band, metres of world z (z = 0 is the
    /// tilt axis of the scan the poses are relative to); the sweep sees the
    /// ceiling ~1.8-2.1 m up, which must not become the map.
    #[arg(long, value_name = "M", default_value_t = TdtkOptions::default().max_height_m,
          value_parser = |s: &str| tilt3d_config::limits::parse_in(s, 0.0, 100.0))]
    max_height_m: f64,
    /// CARMEN: height of the scan plane, metres (default: the config's
    /// mount.d0_m + mount.d1_m).
    #[arg(long, value_name = "M", value_parser = |s: &str| tilt3d_config::limits::parse_in(s, 0.0, 5.0))]
    scanner_height_m: Option<f64>,
    /// CARMEN: nominal time between logged scans, seconds (the logs'
    /// timestamps are unusable); sets the DAF's robot speed and the
    /// forgetting clock.
    #[arg(long, value_name = "S", default_value_t = CarmenOptions::default().scan_period_s,
          value_parser = |s: &str| tilt3d_config::limits::parse_in(s, 0.05, 3600.0))]
    scan_period_s: f64,
    /// CARMEN: replay only the first N scans.
    #[arg(long, value_name = "N")]
    max_scans: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = RobotConfig::load_or_default(args.config.as_deref()).context("loading the configuration")?;
    tilt3d_common::logging::init("tilt3d-replay", &cfg.log.filter);
    // Drawn from the first scan on, after the loaders have logged.
    let bar = indicatif::ProgressBar::hidden();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} scans, {elapsed} (ETA {eta})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let mut progress = |p: Progress| {
        if bar.length() != Some(p.scans_total as u64) {
            bar.set_length(p.scans_total as u64);
            if !args.quiet {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            }
        }
        bar.set_position(p.scans_done as u64);
    };
    let started = std::time::Instant::now();
    let recording = args.recording.as_ref().or(args.mcap.as_ref());
    if let Some(dir) = &args.rosbag2 {
        let file = recording.context("--rosbag2 converts a recording: give FILE.mcap")?;
        let rec = tilt3d_replay::mcap::read_recording(file)?;
        let cfg = match (&args.config, &rec.config_toml) {
            (Some(_), _) => cfg.clone(),
            (None, Some(text)) => {
                RobotConfig::from_toml_str(text, &format!("{} (its robot configuration)", file.display()))?
            }
            (None, None) => anyhow::bail!("{} has no robot configuration: pass --config", file.display()),
        };
        let report = tilt3d_replay::rosbag::recording_to_rosbag2(&rec, &cfg, dir)
            .with_context(|| format!("converting {} into {}", file.display(), dir.display()))?;
        for (topic, n) in &report.topics {
            tracing::info!(topic, messages = n, "rosbag2");
        }
        tracing::info!(bag = %dir.display(), refused = report.refused, wall_s = started.elapsed().as_secs_f64(), "rosbag2 bag written");
        return Ok(());
    }
    let out = match (&args.out, recording) {
        (Some(o), _) => o.clone(),
        (None, Some(r)) => r.with_extension("replay"),
        (None, None) => anyhow::bail!("--out DIR is required for --3dtk and --carmen"),
    };
    let summary: ReplaySummary = if let Some(file) = recording {
        bar.set_prefix("MCAP");
        let opts = McapOptions { config: args.config.is_some().then(|| cfg.clone()), no_mcap: args.no_mcap };
        let (summary, report) = tilt3d_replay::mcap::replay_mcap(file, &out, &opts, &mut progress)
            .with_context(|| format!("replaying {}", file.display()))?;
        let c = &report.comparison;
        tracing::info!(
            matches_recording = report.matches_recording(),
            tiles_compared = c.tiles_compared,
            differing_cells = c.differing_cells,
            verdicts_differing = c.verdicts_differing,
            scans_per_s = report.scans_fed as f64 / report.wall_s.max(1e-9),
            "comparison with the recorded map"
        );
        for why in &report.not_exact_because {
            tracing::warn!("exact reproduction not expected: {why}");
        }
        summary
    } else if let Some(base) = &args.tdtk {
        bar.set_prefix("3DTK");
        let opts = TdtkOptions { max_height_m: args.max_height_m };
        tilt3d_replay::tdtk::replay_3dtk(base, &out, &cfg, &opts, &mut progress)
            .with_context(|| format!("replaying {}", base.display()))?
    } else {
        let log = args.carmen.as_ref().expect("clap requires one log");
        bar.set_prefix("CARMEN");
        let opts = CarmenOptions {
            scanner_height_m: args.scanner_height_m,
            scan_period_s: args.scan_period_s,
            max_scans: args.max_scans,
        };
        tilt3d_replay::carmen::replay_carmen(log, &out, &cfg, &opts, &mut progress)
            .with_context(|| format!("replaying {}", log.display()))?
    };
    bar.finish_and_clear();
    let c = &summary.counters;
    tracing::info!(
        out = %summary.out_dir.display(),
        scans = summary.scans,
        beams_used = c.beams_used,
        beams_daf_rejected = c.beams_daf_rejected,
        beams_no_echo = c.beams_no_echo,
        beams_unused = c.beams_unused,
        obstacle_cells = summary.obstacle_cells,
        free_cells = summary.free_cells,
        unknown_cells = summary.unknown_cells,
        seconds = started.elapsed().as_secs_f64(),
        "done"
    );
    Ok(())
}
