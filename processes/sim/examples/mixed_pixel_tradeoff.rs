//! Experiment 1's trade-off in the simulated world (docs/system.md §7, §11.1):
//! the bundled `mixed-pixel-edge` scene run offline through the real codec
//! and mapper, for each beam jitter (the simulator's `beam_jitter_deg`) and
//! each δ, scored against ground truth. It shows which pairs of "mixed pixels
//! rejected" and "clean beams lost" the error model can give at all.
//! `cargo run --release -p tilt3d-sim --example mixed_pixel_tradeoff`
//!
//! δ is raised above σ_static = 1 cm the way Eq. 11 does it: by counting a
//! target speed while the scene is still (δ = 1 + v_target/25 cm).

use tilt3d_config::RobotConfig;
use tilt3d_sim::Scenario;
use tilt3d_sim::offline::{OfflineOptions, run_offline};

const JITTERS_DEG: [f64; 6] = [0.0, 0.05, 0.1, 0.2, 0.3, 0.5];
const DELTAS_CM: [f64; 3] = [1.0, 2.0, 3.0];
const SEEDS: [u64; 3] = [1, 2, 3];
const DURATION_S: f64 = 30.0;

fn main() -> anyhow::Result<()> {
    let base =
        Scenario::bundled("mixed-pixel-edge").ok_or_else(|| anyhow::anyhow!("mixed-pixel-edge is not bundled"))?;
    let out = tempfile::tempdir()?;
    println!("mixed-pixel-edge, {DURATION_S} s × seeds {SEEDS:?} per row");
    println!(
        "{:>12} {:>8} {:>14} {:>15} {:>12}",
        "jitter (°)", "δ (cm)", "mixed pixels", "mixed rejected", "clean lost"
    );
    for jitter_deg in JITTERS_DEG {
        for delta_cm in DELTAS_CM {
            let mut robot = RobotConfig::default();
            robot.daf.v_target_when_still = true;
            robot.daf.v_target_cmps = (delta_cm - 1.0) * 25.0;
            let (mut mixed, mut mixed_rejected, mut clean, mut clean_lost) = (0u64, 0.0, 0u64, 0.0);
            for seed in SEEDS {
                let mut s = base.clone();
                s.seed = seed;
                s.duration_s = DURATION_S;
                s.scanner.beam_jitter_deg = jitter_deg;
                let opts = OfflineOptions { out_dir: out.path().to_path_buf(), robot: robot.clone(), write_png: false };
                let m = run_offline(&s, &opts)?.metrics;
                mixed += m.mixed_pixel_beams;
                mixed_rejected += m.mixed_pixel_rejection_rate.unwrap_or(0.0) * m.mixed_pixel_beams as f64;
                clean += m.clean_beams_with_range;
                clean_lost += m.clean_beam_loss_rate.unwrap_or(0.0) * m.clean_beams_with_range as f64;
            }
            println!(
                "{:>12.2} {:>8.1} {:>14} {:>14.1}% {:>11.2}%",
                jitter_deg,
                delta_cm,
                mixed,
                100.0 * mixed_rejected / mixed.max(1) as f64,
                100.0 * clean_lost / clean.max(1) as f64
            );
        }
    }
    Ok(())
}
