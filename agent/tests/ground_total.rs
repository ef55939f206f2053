//! ToTal error field over the Eurobot table with 0.2° bearing noise, and
//! `1/|D|` as its reliability measure (Pierlot & Van Droogenbroeck 2014).
//! `cargo test -p swarm-agent --no-default-features --release --test ground_total -- --nocapture`

use swarm_ground::field::Field;
use swarm_ground::total::error_field;

#[test]
fn error_field_median_and_reliability() {
    let f = Field::eurobot();
    let sigma = 0.2f64.to_radians();
    let field = error_field(f.beacons_m, f.size_m, 0.05, sigma, 50, 17);
    let mut cells: Vec<(f64, f64)> = Vec::new();
    for (er, dr) in field.errors_m.iter().zip(&field.inv_abs_d) {
        for (e, d) in er.iter().zip(dr) {
            if e.is_finite() && d.is_finite() {
                cells.push((*e, *d));
            }
        }
    }
    assert_eq!(cells.len(), 60 * 40, "a singular cell centre?");
    cells.sort_by(|a, b| a.1.total_cmp(&b.1));
    let n = cells.len();
    let mean = |s: &[(f64, f64)]| s.iter().map(|c| c.0).sum::<f64>() / s.len() as f64;
    let least = mean(&cells[..n / 10]);
    let most = mean(&cells[9 * n / 10..]);
    let mut errs: Vec<f64> = cells.iter().map(|c| c.0).collect();
    errs.sort_by(|a, b| a.total_cmp(b));
    let p90 = errs[9 * n / 10];
    let max = errs[n - 1];
    eprintln!(
        "TOTAL FIELD 5 cm grid, 50 samples/cell, σ = 0.2° per bearing: median {:.2} mm, 90th percentile {:.2} mm, worst cell {:.1} mm | mean error of the 10 % cells with smallest 1/|D| {:.2} mm, largest 1/|D| {:.2} mm | 1/|D| median {:.3} m⁻², max {:.1} m⁻²",
        field.median_m * 1e3,
        p90 * 1e3,
        max * 1e3,
        least * 1e3,
        most * 1e3,
        cells[n / 2].1,
        cells[n - 1].1
    );
    assert!(field.median_m > 2e-3 && field.median_m < 0.02);
    // 1/|D| ranks the fixes: the least reliable tenth is much worse.
    assert!(most > 3.0 * least, "{most} vs {least}");
}
