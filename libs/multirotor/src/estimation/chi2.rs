//! Chi-square distribution helpers for innovation gating and NEES tests.
//!
//! The CDF of χ²ₖ is the regularised lower incomplete gamma function
//! `F(x; k) = P(k/2, x/2)`. `P(a, x)` is evaluated with its power series
//! `P(a,x) = xᵃ e⁻ˣ / Γ(a+1) · Σₙ xⁿ / ((a+1)…(a+n))` for `x < a + 1` and with
//! the Legendre continued fraction of `Q = 1 − P` otherwise (modified Lentz
//! algorithm; Press et al., *Numerical Recipes*, §6.2). `ln Γ` uses the
//! Stirling series after shifting the argument above 10 with the recurrence
//! `Γ(a+1) = a Γ(a)` (relative error < 1e-15). The inverse CDF is a plain
//! bisection on the monotone CDF, which is slow (≈100 CDF calls) but only ever
//! runs at configuration time, never in the filter's hot path.

// The tables below hold the numerical inverse of this module to 15 digits
// (dof 2: the closed form −2 ln(1 − p));
// the test `hard_coded_quantiles_match_numerical_inverse` checks them against
// `chi2_quantile` and against published 3-decimal tables.

/// χ² quantiles for degrees of freedom 1..=6 at probability 0.99.
pub const CHI2_QUANTILE_P0_99: [f64; 6] = [
    6.634896601021095,
    9.210340371976182,
    11.344866730144126,
    13.276704135988064,
    15.08627246938882,
    16.811893829771254,
];

/// χ² quantiles for degrees of freedom 1..=6 at probability 0.999.
pub const CHI2_QUANTILE_P0_999: [f64; 6] = [
    10.82756617066228,
    13.815510557964274,
    16.26623619623768,
    18.466826952902764,
    20.51500565243232,
    22.45774448482477,
];

/// χ² quantiles for degrees of freedom 1..=6 at probability 0.9999 (the
/// default gate). Dof 2 is exactly `−2 ln 10⁻⁴`; dof 1 is `z²` for the
/// standard normal quantile `z = Φ⁻¹(0.99995) = 3.890 591 886 4`.
pub const CHI2_QUANTILE_P0_9999: [f64; 6] = [
    15.136705226622478,
    18.420680743952364,
    21.10751346615924,
    23.512742444989964,
    25.744831959055468,
    27.856341236012895,
];

/// Natural log of the gamma function for `a > 0`.
pub fn ln_gamma(a: f64) -> f64 {
    if a.is_nan() || a <= 0.0 || !a.is_finite() {
        return f64::NAN;
    }
    // Shift up to z ≥ 10: ln Γ(a) = ln Γ(a+n) − ln(a (a+1) … (a+n−1)).
    let mut z = a;
    let mut shift = 0.0;
    while z < 20.0 {
        shift += z.ln();
        z += 1.0;
    }
    let z2 = z * z;
    let series = 1.0 / (12.0 * z) - 1.0 / (360.0 * z * z2) + 1.0 / (1260.0 * z * z2 * z2)
        - 1.0 / (1680.0 * z * z2 * z2 * z2);
    (z - 0.5) * z.ln() - z + 0.5 * (2.0 * std::f64::consts::PI).ln() + series - shift
}

/// Regularised lower incomplete gamma function `P(a, x)`.
pub fn gamma_p(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if !x.is_finite() {
        return 1.0;
    }
    let log_pref = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        // Power series.
        let mut term = 1.0 / a;
        let mut sum = term;
        let mut n = 1.0;
        while n < 100_000.0 {
            term *= x / (a + n);
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
            n += 1.0;
        }
        (sum * log_pref.exp()).clamp(0.0, 1.0)
    } else {
        // Continued fraction for Q(a, x), modified Lentz.
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        let mut i = 1.0;
        while i < 100_000.0 {
            let an = -i * (i - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
            i += 1.0;
        }
        (1.0 - log_pref.exp() * h).clamp(0.0, 1.0)
    }
}

/// CDF of the χ² distribution with `dof` degrees of freedom.
pub fn chi2_cdf(x: f64, dof: f64) -> f64 {
    gamma_p(0.5 * dof, 0.5 * x)
}

/// Inverse CDF (quantile) of χ²_dof at probability `p ∈ (0, 1)`, by
/// bisection. Returns NaN for invalid arguments.
pub fn chi2_quantile(p: f64, dof: f64) -> f64 {
    if p.is_nan() || p <= 0.0 || p >= 1.0 || dof.is_nan() || dof <= 0.0 || !dof.is_finite() {
        return f64::NAN;
    }
    let mut lo = 0.0;
    let mut hi = dof + 10.0 * (2.0 * dof).sqrt() + 40.0;
    while chi2_cdf(hi, dof) < p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_cdf(mid, dof) < p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-13 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// Gate thresholds for innovation dimensions 1..=6 at probability `p`:
/// the hard-coded tables for the usual probabilities, else computed.
pub fn gate_thresholds(p: f64) -> [f64; 6] {
    let table = |t: &[f64; 6]| *t;
    if (p - 0.9999).abs() < 1e-12 {
        table(&CHI2_QUANTILE_P0_9999)
    } else if (p - 0.999).abs() < 1e-12 {
        table(&CHI2_QUANTILE_P0_999)
    } else if (p - 0.99).abs() < 1e-12 {
        table(&CHI2_QUANTILE_P0_99)
    } else {
        let mut out = [0.0; 6];
        for (i, o) in out.iter_mut().enumerate() {
            *o = chi2_quantile(p, (i + 1) as f64);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_gamma_known_values() {
        assert!((ln_gamma(1.0)).abs() < 1e-13);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-14);
        // Γ(6) = 120
        assert!((ln_gamma(6.0) - 120f64.ln()).abs() < 1e-13);
        // Γ(100.5) via ln Γ(100) + Stirling — compare with recurrence from Γ(0.5).
        let mut acc = std::f64::consts::PI.sqrt().ln();
        let mut z: f64 = 0.5;
        while z < 100.0 {
            acc += z.ln();
            z += 1.0;
        }
        assert!((ln_gamma(100.5) - acc).abs() < 1e-10 * acc.abs());
    }

    #[test]
    fn cdf_closed_forms() {
        // dof 2: F = 1 − e^{−x/2}; dof 1: F = erf(√(x/2)); check dof 2 on both branches.
        for &x in &[0.1f64, 1.0, 3.0, 10.0, 30.0] {
            let exact = 1.0 - (-0.5 * x).exp();
            assert!((chi2_cdf(x, 2.0) - exact).abs() < 1e-13, "x={x}");
        }
        // dof 4: F = 1 − e^{−x/2}(1 + x/2)
        for &x in &[0.5f64, 2.0, 5.0, 12.0, 40.0] {
            let exact = 1.0 - (-0.5 * x).exp() * (1.0 + 0.5 * x);
            assert!((chi2_cdf(x, 4.0) - exact).abs() < 1e-13, "x={x}");
        }
        // Monotone and continuous across the series / continued-fraction switch.
        let k = 5.0;
        let a = 0.5 * k;
        let below = chi2_cdf(2.0 * (a + 1.0) - 1e-9, k);
        let above = chi2_cdf(2.0 * (a + 1.0) + 1e-9, k);
        assert!(above >= below && above - below < 1e-8);
    }

    #[test]
    fn hard_coded_quantiles_match_numerical_inverse() {
        for (p, table) in [
            (0.99, &CHI2_QUANTILE_P0_99),
            (0.999, &CHI2_QUANTILE_P0_999),
            (0.9999, &CHI2_QUANTILE_P0_9999),
        ] {
            for (i, &q) in table.iter().enumerate() {
                let dof = (i + 1) as f64;
                let num = chi2_quantile(p, dof);
                assert!(
                    (num - q).abs() < 1e-9 * q,
                    "p={p} dof={dof}: table {q} vs numerical {num}"
                );
                // And the CDF at the tabulated value is p.
                assert!((chi2_cdf(q, dof) - p).abs() < 1e-12);
            }
        }
        // Published tables (3 decimals), e.g. NIST/SEMATECH e-Handbook §1.3.6.7.4.
        let published = [
            [6.635, 9.210, 11.345, 13.277, 15.086, 16.812],
            [10.828, 13.816, 16.266, 18.467, 20.515, 22.458],
            [15.137, 18.421, 21.108, 23.513, 25.745, 27.856],
        ];
        let tables = [
            &CHI2_QUANTILE_P0_99,
            &CHI2_QUANTILE_P0_999,
            &CHI2_QUANTILE_P0_9999,
        ];
        for (pubrow, table) in published.iter().zip(tables) {
            for (a, b) in pubrow.iter().zip(table.iter()) {
                assert!((a - b).abs() <= 6e-4, "{a} vs {b}");
            }
        }
        // Independent anchors: dof 2 closed form, dof 1 from the normal quantile.
        assert!((CHI2_QUANTILE_P0_9999[1] + 2.0 * 1e-4f64.ln()).abs() < 1e-12);
        let z = 3.890_591_886_413_12_f64;
        assert!((CHI2_QUANTILE_P0_9999[0] - z * z).abs() < 1e-9);
        assert_eq!(gate_thresholds(0.9999), CHI2_QUANTILE_P0_9999);
        let custom = gate_thresholds(0.95);
        assert!((custom[0] - 3.841_458_820_694_124).abs() < 1e-9);
    }

    #[test]
    fn large_dof_quantiles_are_near_wilson_hilferty() {
        // Wilson–Hilferty: χ²_p(k) ≈ k (1 − 2/(9k) + z √(2/(9k)))³.
        let k: f64 = 540.0;
        let z = 1.959_963_984_540_054;
        let wh = k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3);
        let q = chi2_quantile(0.975, k);
        assert!((q - wh).abs() < 0.05, "{q} vs {wh}");
    }
}
