//! `tilt3d-sim`: the simulator's command line (see `--help`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tilt3d_config::RobotConfig;
use tilt3d_sim::Scenario;
use tilt3d_sim::offline::{OfflineOptions, run_offline};
use tilt3d_sim::scenario::{BUNDLED, DEFAULT_SCENARIO};
use tilt3d_sim_devices::host_line::{HostLineConfig, UsbSerialAdapter};

/// Simulated worlds for tilt3d. SCENARIO is a scenario file (docs/interfaces.md)
/// or the name of a bundled one: obstacle-course (default), mixed-pixel-edge,
/// rotating-table, wall-corner.
#[derive(Debug, Parser)]
#[command(name = "tilt3d-sim", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole robot in simulated time, as fast as possible, and write
    /// the map export, beam decisions, ground truth, metrics.json and map.png.
    Offline {
        /// Scenario file or bundled scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
        /// Output directory (created if missing).
        #[arg(long, default_value = "sim-out")]
        out: PathBuf,
        /// Robot configuration TOML for the mapping parameters (default: built-in).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Do not write map.png.
        #[arg(long)]
        no_png: bool,
    },
    /// Run the world in real time as the hardware behind the process group:
    /// the virtual LMS291, turntable controller and robot base on
    /// pseudo-terminals, symlinked at the given paths.
    Online {
        /// Scenario file or bundled scenario name.
        #[arg(default_value = DEFAULT_SCENARIO)]
        scenario: String,
        /// Symlink of the LMS291's serial port.
        #[arg(long, default_value = "/tmp/tilt3d-lms291")]
        lms_link: PathBuf,
        /// Symlink of the turntable motion controller's serial port.
        #[arg(long, default_value = "/tmp/tilt3d-turntable")]
        turntable_link: PathBuf,
        /// Symlink of the robot base's serial port.
        #[arg(long, default_value = "/tmp/tilt3d-base")]
        base_link: PathBuf,
        /// Seconds between the devices coming up and scenario time 0 (the
        /// robot waits at its start pose for the group to attach).
        #[arg(long, default_value_t = 2.0, value_parser = |s: &str| tilt3d_config::limits::parse_in(s, 0.0, 600.0))]
        start_delay_s: f64,
        /// Keep running after the scenario's duration (until Ctrl-C).
        #[arg(long)]
        forever: bool,
        /// The group's robot configuration: the simulator then takes the
        /// `sim` real-time priority and publishes the devices' counters on
        /// the group's heartbeat (shown by `tilt3d-status`).
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        line: LineArgs,
    },
    /// Start only the virtual LMS291 on a pty symlinked at --link.
    Lms291 {
        /// Symlink of the serial port.
        #[arg(long)]
        link: PathBuf,
        /// Ranges from this scenario's world (default: a fixed test scene).
        #[arg(long)]
        scenario: Option<String>,
        /// The group's robot configuration (real-time priority, heartbeat).
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        line: LineArgs,
    },
    /// Check a scenario file and print what it contains.
    Check { scenario: String },
    /// List the bundled scenarios.
    List,
}

/// The serial line between the virtual LMS291 and its host.
#[derive(Debug, Clone, Copy, clap::Args)]
struct LineArgs {
    /// The host's receive buffer (UART + tty layer), bytes: only bytes
    /// beyond it are lost, as a real overrun.
    #[arg(long, default_value_t = tilt3d_sim_devices::host_line::DEFAULT_HOST_BUFFER_BYTES as u32,
          value_parser = clap::value_parser!(u32).range(64..=1_048_576))]
    host_buffer_bytes: u32,
    /// A USB–serial adapter (FTDI-style, 62-byte packets) between the line
    /// and the host, with this latency timer in ms (FTDI default 16).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=255))]
    usb_adapter_latency_ms: Option<u32>,
}

impl LineArgs {
    fn config(self) -> HostLineConfig {
        HostLineConfig {
            host_buffer_bytes: self.host_buffer_bytes as usize,
            adapter: self
                .usb_adapter_latency_ms
                .map(|ms| UsbSerialAdapter { latency_timer_ms: ms, ..UsbSerialAdapter::FTDI_DEFAULT }),
        }
    }
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Offline { scenario, out, config, no_png } => {
            let s = Scenario::resolve(&scenario)?;
            let robot = RobotConfig::load_or_default(config.as_deref())?;
            let opts = OfflineOptions { out_dir: out.clone(), robot, write_png: !no_png };
            let t0 = Instant::now();
            let run = run_offline(&s, &opts).with_context(|| format!("offline run of {}", s.name))?;
            let wall = t0.elapsed();
            let m = &run.metrics;
            let pct = |r: Option<f64>| r.map_or("n/a".to_string(), |r| format!("{:.2} %", r * 100.0));
            println!("{}: {:.1} s simulated in {:.3} s -> {}", s.name, s.duration_s, wall.as_secs_f64(), out.display());
            println!("  mixed pixels rejected  {} of {}", pct(m.mixed_pixel_rejection_rate), m.mixed_pixel_beams);
            println!("  pulse noise rejected   {} of {}", pct(m.pulse_noise_rejection_rate), m.pulse_noise_beams);
            println!("  clean beams lost       {} of {}", pct(m.clean_beam_loss_rate), m.clean_beams_with_range);
            println!(
                "  elevation rmse {:.2} cm, p95 {:.2} cm over {} cells",
                m.elevation_rmse_cm.unwrap_or(f64::NAN),
                m.elevation_p95_cm.unwrap_or(f64::NAN),
                m.elevation_cells_scored
            );
            for o in &m.objects {
                println!(
                    "  {} {} ({:.0} cm): {}",
                    o.kind,
                    o.index,
                    o.height_cm,
                    if o.marked { "marked" } else { "not marked" }
                );
            }
            println!(
                "  false obstacles on open floor {} of {} cells",
                pct(m.false_obstacle_rate_open_floor),
                m.open_floor_cells
            );
            Ok(())
        }
        Command::Online { scenario, lms_link, turntable_link, base_link, start_delay_s, forever, config, line } => {
            let s = Scenario::resolve(&scenario)?;
            anyhow::ensure!(
                start_delay_s.is_finite() && (0.0..=600.0).contains(&start_delay_s),
                "--start-delay-s {start_delay_s} must be within [0, 600]"
            );
            let opts = tilt3d_sim::online::OnlineOptions {
                lms_link,
                turntable_link,
                base_link,
                start_delay: std::time::Duration::from_secs_f64(start_delay_s),
                stop_at_end: !forever,
                line: line.config(),
                robot: config.as_deref().map(RobotConfig::load).transpose()?,
            };
            tilt3d_sim::online::run_online(&s, &opts)?;
            Ok(())
        }
        Command::Lms291 { link, scenario, config, line } => {
            let s = scenario.as_deref().map(Scenario::resolve).transpose()?;
            let robot = config.as_deref().map(RobotConfig::load).transpose()?;
            tilt3d_sim::online::run_lms291_only(s.as_ref(), &link, line.config(), robot.as_ref())?;
            Ok(())
        }
        Command::Check { scenario } => {
            let s = Scenario::resolve(&scenario)?;
            println!(
                "{}: {} s, seed {}, {} turntable segment(s), {} box(es), {} cylinder(s), {} wall(s), {} pedestrian(s)",
                s.name,
                s.duration_s,
                s.seed,
                s.program().len(),
                s.boxes.len(),
                s.cylinders.len(),
                s.walls.len(),
                s.pedestrians.len()
            );
            Ok(())
        }
        Command::List => {
            for (name, _) in BUNDLED {
                println!("{name}");
            }
            Ok(())
        }
    }
}
