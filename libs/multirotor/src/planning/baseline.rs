//! The segment-time refinement this crate used before [`super::minco`]:
//! kept only as the reference its replacement is measured against (the
//! cost comparison in the tests, the side-by-side benchmark). Nothing in
//! the planner calls it; [`super::plan`] uses [`super::minco`].
//!
//! [`reference_refinement`] minimises `F(T) = J(T) + k_T Σ T_i`, where
//! `J(T)` is the optimal cost of the full (constrained) minimum-snap QP for
//! durations `T` (Richter, Bry & Roy 2013, §3; Mellinger & Kumar 2011 §IV
//! use the same numerical gradient with the total time held fixed). The
//! gradient is taken numerically (central differences of `F` in `u = ln T`,
//! which keeps `T > 0` and makes the step scale-free), followed by a
//! projected step `T ← max(T e^{−αg}, T_min)` with Armijo backtracking. An
//! evaluation that is infeasible (constraint mode) or breaks a sampled
//! limit (time-scaling mode) counts as `F = ∞`, so every accepted iterate
//! respects the limits. Each iteration costs `2M + O(1)` QP solves (each
//! `O(M³)` with the dense factorisations of the time): this is what made it
//! slow.

use super::error::PlanError;
use super::request::{plan_with, PlanRequest, PlanResult, Refinement};
use super::time_allocation::{RefineOptions, RefineReport};

/// [`super::plan`] with the reference refinement in place of
/// [`super::minco`] (the same request, validation, initial times and final
/// solve).
pub fn reference_plan(req: &PlanRequest) -> Result<PlanResult, PlanError> {
    plan_with(req, Refinement::Reference)
}

/// Minimise `F(T) = objective(T)` over `T ≥ t_min_s` by projected gradient
/// descent in `ln T` with numerical gradients and Armijo backtracking.
/// `objective` returns `None` for infeasible times (treated as `+∞`);
/// it must be finite at `times_s`. Returns the refined times.
pub fn reference_refinement<F>(
    times_s: &[f64],
    opts: &RefineOptions,
    mut objective: F,
) -> Result<(Vec<f64>, RefineReport), PlanError>
where
    F: FnMut(&[f64]) -> Option<f64>,
{
    let t_min = opts.t_min_s;
    let mut t: Vec<f64> = times_s.iter().map(|x| x.max(t_min)).collect();
    let mut evals = 1;
    let mut f = objective(&t).ok_or_else(|| {
        PlanError::InvalidRequest(
            "time refinement: the initial segment times are infeasible".into(),
        )
    })?;
    let f0 = f;
    let n = t.len();
    let h: f64 = 1e-4;
    let mut step = f64::NAN;
    let mut iterations = 0;
    let mut trial = t.clone();
    for _ in 0..opts.max_iterations {
        iterations += 1;
        // ---- numerical gradient in u = ln T
        let mut g = vec![0.0; n];
        for i in 0..n {
            trial.copy_from_slice(&t);
            trial[i] = t[i] * h.exp();
            let fp = objective(&trial);
            evals += 1;
            let fm = if t[i] * (-h).exp() >= t_min {
                trial[i] = t[i] * (-h).exp();
                evals += 1;
                objective(&trial)
            } else {
                None
            };
            g[i] = match (fp, fm) {
                (Some(p), Some(m)) => (p - m) / (2.0 * h),
                (Some(p), None) => (p - f) / h,
                (None, Some(m)) => (f - m) / h,
                (None, None) => 0.0,
            };
            // projection: at the lower bound, do not push further down
            if t[i] <= t_min * (1.0 + 1e-12) && g[i] > 0.0 {
                g[i] = 0.0;
            }
        }
        let gmax = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if gmax == 0.0 || !gmax.is_finite() {
            break;
        }
        if !step.is_finite() {
            step = 0.5 / gmax;
        } else {
            step = (step * 2.0).min(0.5 / gmax);
        }
        // ---- backtracking line search
        let mut accepted = None;
        for _ in 0..30 {
            let mut decrease = 0.0;
            for i in 0..n {
                trial[i] = (t[i] * (-step * g[i]).exp()).max(t_min);
                decrease += g[i] * (t[i].ln() - trial[i].ln());
            }
            evals += 1;
            if let Some(ft) = objective(&trial) {
                if ft <= f - 1e-4 * decrease && ft < f {
                    accepted = Some(ft);
                    break;
                }
            }
            step *= 0.5;
        }
        let Some(ft) = accepted else { break };
        let rel = (f - ft) / f.abs().max(f64::MIN_POSITIVE);
        t.copy_from_slice(&trial);
        f = ft;
        if rel < opts.rel_tol {
            break;
        }
    }
    Ok((
        t,
        RefineReport {
            initial_objective: f0,
            final_objective: f,
            initial_times_s: times_s.to_vec(),
            iterations,
            evaluations: evals,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refinement_finds_the_scalar_optimum() {
        // F(T) = c T^-7 + k T has its minimum at T* = (7c/k)^(1/8).
        let (c, k) = (3.0, 0.5);
        let opts = RefineOptions {
            k_t: k,
            max_iterations: 200,
            rel_tol: 1e-12,
            ..Default::default()
        };
        let (t, rep) =
            reference_refinement(&[4.0], &opts, |t| Some(c * t[0].powi(-7) + k * t[0])).unwrap();
        let t_star = (7.0 * c / k).powf(0.125);
        assert!(
            (t[0] - t_star).abs() < 1e-3 * t_star,
            "{} vs {t_star}",
            t[0]
        );
        assert!(rep.final_objective < rep.initial_objective);
    }

    #[test]
    fn refinement_respects_t_min_and_infeasible_region() {
        let opts = RefineOptions {
            t_min_s: 0.5,
            ..Default::default()
        };
        // monotone decreasing in T → pushed to t_min
        let (t, _) = reference_refinement(&[2.0, 3.0], &opts, |t| Some(t.iter().sum())).unwrap();
        assert!(t.iter().all(|x| (*x - 0.5).abs() < 1e-9), "{t:?}");
        // infeasible below 1.5 s
        let (t, _) =
            reference_refinement(&[2.0], &opts, |t| (t[0] >= 1.5).then_some(t[0])).unwrap();
        assert!(t[0] >= 1.5 && t[0] < 1.6, "{t:?}");
    }
}
