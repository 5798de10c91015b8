//! The DAF's trade-off curve (docs/system.md §7), measured through the filter.

#[path = "common/daf_sim.rs"]
mod daf_sim;

#[test]
fn clean_loss_matches_system_md_and_mixed_pixels_go() {
    let sigma = 1.0;
    let r = daf_sim::measure(sigma, &[1.0, 2.0, 3.0], 400_000, 99);
    // docs/system.md §7: ~10 % of clean ranges fail at δ = σ, 1.2 % at 2σ, 0.07 % at 3σ.
    assert!((r[0].clean_lost - 0.10).abs() < 0.015, "δ=σ: {}", r[0].clean_lost);
    assert!((r[1].clean_lost - 0.012).abs() < 0.003, "δ=2σ: {}", r[1].clean_lost);
    assert!(r[2].clean_lost > 0.0002 && r[2].clean_lost < 0.0014, "δ=3σ: {}", r[2].clean_lost);
    // Experiment 1 (still scene, δ = σ_static = 1 cm): ~98 % of mixed pixels go.
    assert!(r[0].mixed_rejected > 0.95, "{}", r[0].mixed_rejected);
    for x in &r {
        assert!(x.pulse_rejected > 0.99, "δ={}: {}", x.delta_cm, x.pulse_rejected);
    }
}

#[test]
fn the_curve_is_monotone_in_delta() {
    let r = daf_sim::measure(1.0, &[0.5, 1.0, 2.0, 3.0, 5.0, 8.0], 50_000, 7);
    for w in r.windows(2) {
        assert!(w[1].clean_lost <= w[0].clean_lost, "{} → {}", w[0].delta_cm, w[1].delta_cm);
        assert!(w[1].mixed_rejected <= w[0].mixed_rejected + 1e-3);
    }
    // Moving (δ = 8 cm at 400 cm, 25 cm/s): over half of the mixed pixels
    // (uniform over an 80 cm jump, re-mixed every scan) still go.
    assert!(r[5].mixed_rejected > 0.5, "{}", r[5].mixed_rejected);
    assert!(r[5].clean_lost < 1e-4);
}
