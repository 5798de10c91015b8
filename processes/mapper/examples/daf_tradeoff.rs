//! Prints the DAF trade-off (docs/system.md §7): for δ over a range of multiples
//! of σ, the share of clean ranges lost against the share of mixed pixels
//! (edge at 1.5 m, background 0.8 m behind) and pulse noise rejected.
//! `cargo run --release -p tilt3d-mapper --example daf_tradeoff`

#[path = "../tests/common/daf_sim.rs"]
mod daf_sim;

fn main() {
    let sigma = 1.0;
    let deltas = [0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 8.0, 12.0];
    println!("σ = {sigma} cm; 1,000,000 trials per δ");
    println!("{:>8} {:>12} {:>15} {:>15}", "δ (cm)", "clean lost", "mixed rejected", "pulse rejected");
    for r in daf_sim::measure(sigma, &deltas, 1_000_000, 2024) {
        println!(
            "{:>8.2} {:>11.3}% {:>14.1}% {:>14.2}%",
            r.delta_cm,
            100.0 * r.clean_lost,
            100.0 * r.mixed_rejected,
            100.0 * r.pulse_rejected
        );
    }
}
