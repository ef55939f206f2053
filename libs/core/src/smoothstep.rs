//! The quintic smoothstep, the one ramp of every smooth start and stop:
//! `β(u) = 10u³ − 15u⁴ + 6u⁵` on `[0, 1]`, rising from 0 to 1 with zero
//! first and second derivatives at both ends (so a velocity ramped by `β`
//! has continuous acceleration and jerk, and a position ramped by it has
//! continuous velocity and acceleration).

/// `[∫₀ᵘ β, β, β', β'', β''']` at `u`, clamped to `[0, 1]`:
/// `∫β = 2.5u⁴ − 3u⁵ + u⁶`, `β' = 30u² − 60u³ + 30u⁴`,
/// `β'' = 60u − 180u² + 120u³`, `β''' = 60 − 360u + 360u²`.
pub fn quintic(u: f64) -> [f64; 5] {
    let u = u.clamp(0.0, 1.0);
    [
        2.5 * u.powi(4) - 3.0 * u.powi(5) + u.powi(6),
        10.0 * u.powi(3) - 15.0 * u.powi(4) + 6.0 * u.powi(5),
        30.0 * u * u - 60.0 * u.powi(3) + 30.0 * u.powi(4),
        60.0 * u - 180.0 * u * u + 120.0 * u.powi(3),
        60.0 - 360.0 * u + 360.0 * u * u,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_are_flat_and_derivatives_are_consistent() {
        let [i0, b0, d0, dd0, _] = quintic(0.0);
        let [i1, b1, d1, dd1, _] = quintic(1.0);
        assert_eq!([i0, b0, d0, dd0], [0.0; 4]);
        assert!((i1 - 0.5).abs() < 1e-15 && (b1 - 1.0).abs() < 1e-15);
        assert!(d1.abs() < 1e-12 && dd1.abs() < 1e-12);
        assert_eq!(quintic(-1.0), quintic(0.0));
        assert_eq!(quintic(2.0), quintic(1.0));
        // each entry is the derivative of the one before (central differences)
        let h = 1e-6;
        for u in [0.1, 0.37, 0.5, 0.81] {
            let (a, b, c) = (quintic(u - h), quintic(u), quintic(u + h));
            for k in 0..4 {
                let fd = (c[k] - a[k]) / (2.0 * h);
                assert!(
                    (fd - b[k + 1]).abs() < 1e-6,
                    "u {u}, order {k}: {fd} vs {}",
                    b[k + 1]
                );
            }
        }
        // symmetric: β(1 − u) = 1 − β(u)
        assert!((quintic(0.3)[1] + quintic(0.7)[1] - 1.0).abs() < 1e-14);
    }
}
