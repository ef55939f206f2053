//! Request/response API of the minimum-snap planner: [`PlanRequest`] (serde,
//! so a JSON or TOML file can describe it; SI units in field names) and
//! [`plan`].
//!
//! Example (TOML):
//!
//! ```toml
//! v_max_m_s = 2.0
//! a_max_m_s2 = 3.0
//! refine_times = true
//! thrust = { mass_kg = 0.03, max_thrust_n = 0.575 }
//! [[waypoints]]
//! p_m = [0.0, 0.0, 1.0]
//! yaw_rad = 0.0
//! [[waypoints]]
//! p_m = [1.0, 1.0, 1.5]
//! free = true
//! [[waypoints]]
//! p_m = [2.0, 0.0, 1.0]
//! ```

use super::baseline::reference_refinement;
use super::error::{ConstraintFamily, PlanError};
use super::limit_penalty::LimitPenalty;
use super::min_snap::{
    self, BoundaryConditions, BoxBounds, Constraints, Cost, LimitNorm, MinSnapProblem, SolveMethod,
    SolverChoice, SolverStats, ThrustLimit,
};
use super::minco::{minimise, TimeObjective};
use super::time_allocation::{
    initial_times, norm_of, required_time_scale, specific_thrust, within_limits, DynamicLimits,
    RefineOptions, RefineReport,
};
use crate::finite3;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use swarm_core::G;
use swarm_proto::trajectory::{Trajectory, MAX_SEGMENTS};

/// One waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Position, m (world frame, z up).
    #[serde(alias = "p")]
    pub p_m: [f64; 3],
    /// Yaw, rad; `None` leaves the yaw free here (continuity only). Given
    /// yaws are unwrapped so that each lies within π of the previous given
    /// one (shortest turn); with no yaw at all the first waypoint gets 0.
    #[serde(default, alias = "yaw")]
    pub yaw_rad: Option<f64>,
    /// `true`: no position constraint here, only continuity (the position
    /// still seeds the time allocation and is a corridor vertex). The first
    /// and last waypoints cannot be free.
    #[serde(default)]
    pub free: bool,
}

impl Waypoint {
    pub fn new(p_m: [f64; 3]) -> Self {
        Self {
            p_m,
            yaw_rad: None,
            free: false,
        }
    }
}

/// How `v_max_m_s`, `a_max_m_s2` and `thrust` are enforced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitMode {
    /// As QP constraints at the sample points (Clarabel).
    #[default]
    Constraints,
    /// Only through the segment times (uniform scaling, and refinement
    /// steps that break a sampled limit are rejected); the QP has no
    /// dynamic inequalities, so without corridor/box it is solved in closed
    /// form. The given segment times are scaled too.
    TimeScaling,
}

/// A minimum-snap planning request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlanRequest {
    /// At least two waypoints.
    pub waypoints: Vec<Waypoint>,
    /// Segment durations (one per segment), s. Without them the times come
    /// from the trapezoidal profile with `v_max_m_s`, `a_max_m_s2`, scaled
    /// to the limits (see [`super::time_allocation`]).
    pub segment_times_s: Option<Vec<f64>>,
    pub v_max_m_s: Option<f64>,
    pub a_max_m_s2: Option<f64>,
    /// Euclidean (second-order cone) or per-axis (box) velocity and
    /// acceleration bounds.
    pub limit_norm: LimitNorm,
    pub limit_mode: LimitMode,
    /// `m ‖a + g e_z‖ ≤ T_max` (see [`ThrustLimit::from_vehicle`]).
    pub thrust: Option<ThrustLimit>,
    /// Radius of the corridor around each straight segment, m.
    pub corridor_half_width_m: Option<f64>,
    /// Workspace box on the position.
    pub workspace_box: Option<BoxBounds>,
    pub boundary: BoundaryConditions,
    /// Refine the segment times by minimising `J + k_T Σ T`.
    pub refine_times: bool,
    pub refine: RefineOptions,
    /// Sample points per segment for the inequality constraints.
    pub samples_per_segment: usize,
    /// `μ_ψ`: weight of `∫ψ''²` in the total cost.
    pub yaw_weight: f64,
    pub solver: SolverChoice,
    /// Start time of the trajectory (simulation time), s.
    pub t0_s: f64,
}

impl Default for PlanRequest {
    fn default() -> Self {
        Self {
            waypoints: Vec::new(),
            segment_times_s: None,
            v_max_m_s: None,
            a_max_m_s2: None,
            limit_norm: LimitNorm::default(),
            limit_mode: LimitMode::default(),
            thrust: None,
            corridor_half_width_m: None,
            workspace_box: None,
            boundary: BoundaryConditions::default(),
            refine_times: false,
            refine: RefineOptions::default(),
            samples_per_segment: 12,
            yaw_weight: 1.0,
            solver: SolverChoice::default(),
            t0_s: 0.0,
        }
    }
}

impl PlanRequest {
    /// Parse a request from JSON text.
    pub fn from_json_str(text: &str) -> Result<Self, PlanError> {
        serde_json::from_str(text).map_err(|e| PlanError::InvalidRequest(format!("JSON: {e}")))
    }

    /// Parse a request from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, PlanError> {
        toml::from_str(text).map_err(|e| PlanError::InvalidRequest(format!("TOML: {e}")))
    }

    fn dynamic_limits(&self) -> DynamicLimits {
        DynamicLimits {
            v_max_m_s: self.v_max_m_s,
            a_max_m_s2: self.a_max_m_s2,
            norm: self.limit_norm,
            thrust: self.thrust,
        }
    }
}

/// The planner's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanResult {
    pub trajectory: Trajectory,
    /// Cost of the returned trajectory.
    pub cost: Cost,
    /// Final segment durations, s.
    pub segment_times_s: Vec<f64>,
    /// Present when `refine_times` was requested.
    pub refinement: Option<RefineReport>,
    /// Statistics summed over every QP solved for this plan (time scaling
    /// and refinement included); sizes are those of the final QP.
    pub stats: SolverStats,
}

fn invalid(msg: impl Into<String>) -> PlanError {
    PlanError::InvalidRequest(msg.into())
}

fn positive(name: &str, v: Option<f64>) -> Result<(), PlanError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => {
            Err(invalid(format!("{name} must be > 0, got {x}")))
        }
        _ => Ok(()),
    }
}

/// Unwrap the given yaws so each is within π of the previous given one;
/// with no yaw at all the first waypoint gets yaw 0.
fn unwrap_yaws(wps: &[Waypoint]) -> Vec<Option<f64>> {
    let mut out: Vec<Option<f64>> = wps.iter().map(|w| w.yaw_rad).collect();
    let mut prev: Option<f64> = None;
    for y in out.iter_mut().flatten() {
        if let Some(p) = prev {
            *y -= TAU * ((*y - p + PI) / TAU).floor();
        }
        prev = Some(*y);
    }
    if out.iter().all(|y| y.is_none()) {
        out[0] = Some(0.0);
    }
    out
}

/// Validate `req` and check the infeasibilities visible without solving.
/// The checks run in a fixed order and the first problem found is returned.
fn validate(req: &PlanRequest) -> Result<(), PlanError> {
    validate_waypoints(req)?;
    validate_timing(req)?;
    validate_tuning(req)?;
    validate_boundary_finite(req)?;
    if let Some(t) = req.thrust {
        validate_thrust(&t)?;
    }
    if let Some(b) = req.workspace_box {
        validate_workspace_box(&b, &req.waypoints)?;
    }
    check_boundary_limits(req)
}

/// Waypoint count, finiteness, fixed ends.
fn validate_waypoints(req: &PlanRequest) -> Result<(), PlanError> {
    let n = req.waypoints.len();
    if n < 2 {
        return Err(invalid(format!("need at least 2 waypoints, got {n}")));
    }
    if n - 1 > MAX_SEGMENTS {
        return Err(invalid(format!(
            "too many segments ({} > {MAX_SEGMENTS})",
            n - 1
        )));
    }
    for (i, w) in req.waypoints.iter().enumerate() {
        if !finite3(&w.p_m) {
            return Err(invalid(format!("waypoints[{i}].p_m must be finite")));
        }
        if w.yaw_rad.is_some_and(|y| !y.is_finite()) {
            return Err(invalid(format!("waypoints[{i}].yaw_rad must be finite")));
        }
    }
    if req.waypoints[0].free || req.waypoints[n - 1].free {
        return Err(invalid("the first and last waypoints cannot be free"));
    }
    Ok(())
}

/// Segment times, or the speed and acceleration limits that allocate them;
/// positive limits.
fn validate_timing(req: &PlanRequest) -> Result<(), PlanError> {
    let n = req.waypoints.len();
    if let Some(t) = &req.segment_times_s {
        if t.len() != n - 1 {
            return Err(invalid(format!(
                "segment_times_s needs {} entries (one per segment), got {}",
                n - 1,
                t.len()
            )));
        }
        if let Some(i) = t.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(invalid(format!(
                "segment_times_s[{i}] must be finite and > 0"
            )));
        }
    } else if req.v_max_m_s.is_none() || req.a_max_m_s2.is_none() {
        return Err(invalid(
            "without segment_times_s both v_max_m_s and a_max_m_s2 are needed for time allocation",
        ));
    }
    positive("v_max_m_s", req.v_max_m_s)?;
    positive("a_max_m_s2", req.a_max_m_s2)?;
    positive("corridor_half_width_m", req.corridor_half_width_m)?;
    Ok(())
}

/// Start time, yaw weight, sampling and refinement options.
fn validate_tuning(req: &PlanRequest) -> Result<(), PlanError> {
    if !(req.t0_s.is_finite()) {
        return Err(invalid("t0_s must be finite"));
    }
    if !(req.yaw_weight.is_finite() && req.yaw_weight >= 0.0) {
        return Err(invalid("yaw_weight must be finite and >= 0"));
    }
    if req.samples_per_segment == 0 || req.samples_per_segment > 1000 {
        return Err(invalid("samples_per_segment must be in 1..=1000"));
    }
    let r = &req.refine;
    if !(r.k_t.is_finite() && r.k_t > 0.0) {
        return Err(invalid("refine.k_t must be > 0"));
    }
    if !(r.t_min_s.is_finite() && r.t_min_s > 0.0) {
        return Err(invalid("refine.t_min_s must be > 0"));
    }
    if !(r.rel_tol.is_finite() && r.rel_tol >= 0.0) {
        return Err(invalid("refine.rel_tol must be >= 0"));
    }
    Ok(())
}

/// Both boundary states finite.
fn validate_boundary_finite(req: &PlanRequest) -> Result<(), PlanError> {
    for (name, e) in [("start", &req.boundary.start), ("end", &req.boundary.end)] {
        if !(finite3(&e.velocity_m_s)
            && finite3(&e.acceleration_m_s2)
            && finite3(&e.jerk_m_s3)
            && e.yaw_rate_rad_s.is_finite())
        {
            return Err(invalid(format!("boundary.{name} must be finite")));
        }
    }
    Ok(())
}

/// Positive mass and thrust, and enough thrust to hover.
fn validate_thrust(t: &ThrustLimit) -> Result<(), PlanError> {
    if !(t.mass_kg.is_finite() && t.mass_kg > 0.0) {
        return Err(invalid("thrust.mass_kg must be > 0"));
    }
    if !(t.max_thrust_n.is_finite() && t.max_thrust_n > 0.0) {
        return Err(invalid("thrust.max_thrust_n must be > 0"));
    }
    let hover = t.mass_kg * G;
    if t.max_thrust_n < hover {
        return Err(PlanError::ThrustBelowHover {
            max_thrust_n: t.max_thrust_n,
            hover_n: hover,
        });
    }
    Ok(())
}

/// A non-empty finite box containing every fixed waypoint.
fn validate_workspace_box(b: &BoxBounds, waypoints: &[Waypoint]) -> Result<(), PlanError> {
    if !(finite3(&b.min_m) && finite3(&b.max_m)) || (0..3).any(|a| b.min_m[a] >= b.max_m[a]) {
        return Err(invalid(
            "workspace_box needs finite min_m < max_m on every axis",
        ));
    }
    for (i, w) in waypoints.iter().enumerate() {
        if !w.free && !b.contains(w.p_m) {
            return Err(PlanError::WaypointOutsideBox {
                index: i,
                p_m: w.p_m,
            });
        }
    }
    Ok(())
}

/// Boundary states against the bounds (the trajectory's two ends are
/// fixed by them, so the QP does not sample there).
fn check_boundary_limits(req: &PlanRequest) -> Result<(), PlanError> {
    for (end, e) in [("start", &req.boundary.start), ("end", &req.boundary.end)] {
        let check = |fam, value: f64, bound: f64, what: &str| {
            if value > bound {
                Err(PlanError::BoundaryViolatesLimit {
                    family: fam,
                    end,
                    detail: format!("{what} {value} > {bound}"),
                })
            } else {
                Ok(())
            }
        };
        if let Some(v) = req.v_max_m_s {
            check(
                ConstraintFamily::Velocity,
                norm_of(e.velocity_m_s, req.limit_norm),
                v,
                "speed (m/s)",
            )?;
        }
        if let Some(a) = req.a_max_m_s2 {
            check(
                ConstraintFamily::Acceleration,
                norm_of(e.acceleration_m_s2, req.limit_norm),
                a,
                "acceleration (m/s²)",
            )?;
        }
        if let Some(t) = req.thrust {
            let a = e.acceleration_m_s2;
            let thrust = t.mass_kg * specific_thrust(a);
            check(
                ConstraintFamily::Thrust,
                thrust,
                t.max_thrust_n,
                "thrust (N)",
            )?;
        }
    }
    Ok(())
}

fn accumulate(total: &mut SolverStats, s: &SolverStats) {
    total.qp_solves += s.qp_solves;
    total.iterations += s.iterations;
    total.clarabel_solve_time_s += s.clarabel_solve_time_s;
    if s.method == SolveMethod::Clarabel {
        total.method = SolveMethod::Clarabel;
    }
    total.variables = s.variables;
    total.equality_rows = s.equality_rows;
    total.cone_rows = s.cone_rows;
}

/// Which segment-time refinement [`plan_with`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Refinement {
    /// [`super::minco`]: closed-form gradients, L-BFGS, `O(M)` per step.
    Minco,
    /// [`super::baseline`]: numerical gradients of the QP cost (reference only).
    Reference,
}

/// Plan a minimum-snap trajectory (see [`super::min_snap`] for the problem
/// and [`super::time_allocation`] for the segment times).
pub fn plan(req: &PlanRequest) -> Result<PlanResult, PlanError> {
    plan_with(req, Refinement::Minco)
}

/// What the refinement step needs of a validated request.
struct Setup<'a> {
    req: &'a PlanRequest,
    problem: &'a MinSnapProblem,
    limits: DynamicLimits,
    /// `limit_mode == Constraints`.
    enforce: bool,
}

impl Setup<'_> {
    /// In time-scaling mode, whether `traj` meets the sampled limits.
    fn time_scaling_ok(&self, traj: &Trajectory) -> bool {
        self.enforce || within_limits(traj, &self.limits, self.req.samples_per_segment, 1e-6)
    }

    /// `J + k_T Σ T` of a solution at `times`.
    fn objective(&self, sol: &min_snap::MinSnapSolution, times: &[f64]) -> f64 {
        sol.cost.total + self.req.refine.k_t * times.iter().sum::<f64>()
    }

    fn has_limits(&self) -> bool {
        self.limits.v_max_m_s.is_some()
            || self.limits.a_max_m_s2.is_some()
            || self.limits.thrust.is_some()
    }
}

/// The refined times, the report and (for [`Refinement::Minco`]) the
/// solution at those times.
type Refined = (Vec<f64>, RefineReport, Option<min_snap::MinSnapSolution>);

/// [`plan`] with the refinement `method`.
pub(super) fn plan_with(req: &PlanRequest, method: Refinement) -> Result<PlanResult, PlanError> {
    validate(req)?;
    let limits = req.dynamic_limits();
    let enforce = req.limit_mode == LimitMode::Constraints;
    let constraints = Constraints {
        v_max_m_s: req.v_max_m_s.filter(|_| enforce),
        a_max_m_s2: req.a_max_m_s2.filter(|_| enforce),
        norm: req.limit_norm,
        thrust: req.thrust.filter(|_| enforce),
        corridor_half_width_m: req.corridor_half_width_m,
        workspace_box: req.workspace_box,
    };
    let problem = MinSnapProblem {
        points_m: req.waypoints.iter().map(|w| w.p_m).collect(),
        fixed: req.waypoints.iter().map(|w| !w.free).collect(),
        yaw_rad: unwrap_yaws(&req.waypoints),
        boundary: req.boundary,
        constraints,
        samples_per_segment: req.samples_per_segment,
        yaw_weight: req.yaw_weight,
        solver: req.solver,
    };
    let setup = Setup {
        req,
        problem: &problem,
        limits,
        enforce,
    };
    let mut stats = SolverStats {
        method: SolveMethod::ClosedForm,
        qp_solves: 0,
        iterations: 0,
        clarabel_solve_time_s: 0.0,
        variables: 0,
        equality_rows: 0,
        cone_rows: 0,
    };
    let t_min = req.refine.t_min_s;

    // ---- segment times
    let mut times = match &req.segment_times_s {
        Some(t) => t.clone(),
        None => initial_times(
            &problem.points_m,
            req.v_max_m_s.unwrap_or(1.0),
            req.a_max_m_s2.unwrap_or(1.0),
            t_min,
        ),
    };
    if setup.has_limits() && (req.segment_times_s.is_none() || !enforce) {
        scale_onto_limits(&setup, &mut times, &mut stats)?;
    }

    // ---- refinement
    let mut refinement = None;
    let mut refined_solution = None;
    if req.refine_times {
        let (t_new, report, sol) = match method {
            Refinement::Minco => refine_minco(&setup, &times, &mut stats)?,
            Refinement::Reference => refine_reference(&setup, &times, &mut stats)?,
        };
        times = t_new;
        refinement = Some(report);
        refined_solution = sol;
    }

    let sol = match refined_solution {
        Some(sol) => sol,
        None => {
            let sol = min_snap::solve(&problem, &times, req.t0_s)?;
            accumulate(&mut stats, &sol.stats);
            sol
        }
    };
    if !setup.time_scaling_ok(&sol.trajectory) {
        return Err(PlanError::Solver(
            "time scaling could not meet the dynamic limits at the samples".into(),
        ));
    }
    Ok(PlanResult {
        trajectory: sol.trajectory,
        cost: sol.cost,
        segment_times_s: times,
        refinement,
        stats,
    })
}

/// Uniform scaling of the unconstrained solution onto the limits
/// ([`super::time_allocation`], step 2).
fn scale_onto_limits(
    setup: &Setup,
    times: &mut [f64],
    stats: &mut SolverStats,
) -> Result<(), PlanError> {
    let free_problem = MinSnapProblem {
        constraints: Constraints::default(),
        solver: SolverChoice::Auto,
        ..setup.problem.clone()
    };
    let t_min = setup.req.refine.t_min_s;
    for _ in 0..8 {
        let sol = min_snap::solve(&free_problem, times, setup.req.t0_s)?;
        accumulate(stats, &sol.stats);
        let alpha = required_time_scale(
            &sol.trajectory,
            &setup.limits,
            setup.req.samples_per_segment,
        );
        if (0.999..=1.0).contains(&alpha) {
            break;
        }
        // a tiny margin so the (exactly saturated) samples stay feasible
        let alpha = alpha * 1.000_001;
        times.iter_mut().for_each(|t| *t = (*t * alpha).max(t_min));
    }
    Ok(())
}

/// The best times found so far by [`refine_minco`], by the constrained `F`.
struct Candidates<'a> {
    setup: &'a Setup<'a>,
    best: (Vec<f64>, f64, min_snap::MinSnapSolution),
    /// Evaluations of `F` (banded solves and QPs).
    evaluations: usize,
}

impl Candidates<'_> {
    /// Solve the QP at `cand`; keep it when it respects the limits and
    /// lowers `F`. Returns its `F` (`None`: infeasible).
    fn consider(&mut self, cand: Vec<f64>, stats: &mut SolverStats) -> Option<f64> {
        self.evaluations += 1;
        let (req, problem) = (self.setup.req, self.setup.problem);
        let sol = min_snap::solve_inner(problem, &cand, req.t0_s, false).ok()?;
        accumulate(stats, &sol.stats);
        if !self.setup.time_scaling_ok(&sol.trajectory) {
            return None;
        }
        let f = self.setup.objective(&sol, &cand);
        if f < self.best.1 {
            self.best = (cand, f, sol);
        }
        Some(f)
    }
}

/// Golden-section steps of the uniform-scale search in [`refine_minco`].
const GOLDEN_STEPS: usize = 5;
/// First step of the walk down the uniform scale in [`refine_minco`].
const FIRST_SCALE_STEP: f64 = 0.01;

/// The refinement of [`super::minco`]: the optimum `T*` of `J + k_T Σ T`
/// without inequality constraints, then the constrained QP at `T*`. When
/// the constraints are active there (the QP's `F` exceeds the unconstrained
/// one) or the QP is infeasible, more candidates: the times scaled from
/// `T*` onto the limits (time scaling, step 2 of
/// [`super::time_allocation`]); the optimum of `F` plus the penalty of
/// [`super::limit_penalty`] (weights `10²` and `10⁴` times `F(T*)`), scaled
/// onto the limits; and, in constraint mode, where the QP reshapes the
/// trajectory against binding limits, a search over a uniform scale of the
/// best times in `[½, 1]` (a walk down from 1 with doubling steps that
/// brackets the minimum, then, when the walk descended, golden-section
/// steps in the bracket). The candidate with the lowest
/// constrained `F` that respects every limit wins; the initial times are
/// a candidate, so the refinement never raises `F`.
fn refine_minco(
    setup: &Setup,
    times: &[f64],
    stats: &mut SolverStats,
) -> Result<Refined, PlanError> {
    let (req, problem) = (setup.req, setup.problem);
    let first = solve_first(setup, times, stats)?;
    if !setup.time_scaling_ok(&first.trajectory) {
        return Err(invalid(
            "time refinement: the initial segment times are infeasible",
        ));
    }
    let f0 = setup.objective(&first, times);
    let obj = TimeObjective::new(problem, times, req.refine.k_t);
    let out = minimise(&obj, times, &req.refine)?;
    let mut cands = Candidates {
        setup,
        best: (times.to_vec(), f0, first),
        evaluations: out.evaluations + 1,
    };
    let f_star = cands.consider(out.times_s.clone(), stats);
    let active = f_star.is_none_or(|f| f > out.objective * (1.0 + 1e-7));
    let (mut iterations, mut penalised_evaluations) = (out.iterations, 0);
    if active && setup.has_limits() {
        let mut scaled = out.times_s.clone();
        scale_onto_limits(setup, &mut scaled, stats)?;
        // the penalised objective from the (feasible) scaled times, with a
        // growing weight, then onto the limits again
        let mut t_pen = scaled.clone();
        for rho in [1e2, 1e4] {
            let pen = LimitPenalty {
                limits: setup.limits,
                samples_per_segment: req.samples_per_segment,
                weight: rho * out.objective.abs(),
            };
            let obj = TimeObjective::new(problem, times, req.refine.k_t).with_penalty(Some(pen));
            let o = minimise(&obj, &t_pen, &req.refine)?;
            iterations += o.iterations;
            penalised_evaluations += o.evaluations;
            t_pen = o.times_s;
        }
        scale_onto_limits(setup, &mut t_pen, stats)?;
        cands.consider(scaled, stats);
        cands.consider(t_pen, stats);
        if setup.enforce {
            // the QP can reshape the trajectory where the limits bind:
            // F(s T) over the uniform scale s ∈ [½, 1] of the best times so
            // far (infeasible: F = ∞). Walk down from s = 1 with doubling
            // steps until F stops falling (so at most one infeasible QP on
            // the walk), then golden-section steps in the bracket.
            let base = cands.best.0.clone();
            let at = |s: f64| {
                base.iter()
                    .map(|t| (t * s).max(req.refine.t_min_s))
                    .collect()
            };
            let (mut upper, mut mid, mut f_mid) = (1.0f64, 1.0f64, cands.best.1);
            let mut step = FIRST_SCALE_STEP;
            let lower = loop {
                let s = (mid - step).max(0.5);
                let f = cands.consider(at(s), stats).unwrap_or(f64::INFINITY);
                if f >= f_mid || s <= 0.5 {
                    break s;
                }
                (upper, mid, f_mid) = (mid, s, f);
                step *= 2.0;
            };
            // no descent on the first step (1 % shorter): with F(s T)
            // unimodal its minimum lies in [0.99, 1], next to the value at
            // s = 1; no golden-section search (each step is a QP with the
            // limits binding, the dearest candidates of the refinement)
            let steps = if mid < 1.0 { GOLDEN_STEPS } else { 0 };
            let phi = 0.5 * (5f64.sqrt() - 1.0);
            let (mut lo, mut hi) = (lower, upper);
            let mut x1 = hi - phi * (hi - lo);
            let mut x2 = lo + phi * (hi - lo);
            let (mut f1, mut f2) = (f64::INFINITY, f64::INFINITY);
            if steps > 0 {
                f1 = cands.consider(at(x1), stats).unwrap_or(f64::INFINITY);
                f2 = cands.consider(at(x2), stats).unwrap_or(f64::INFINITY);
            }
            for _ in 0..steps {
                if f1 < f2 {
                    (hi, x2, f2) = (x2, x1, f1);
                    x1 = hi - phi * (hi - lo);
                    f1 = cands.consider(at(x1), stats).unwrap_or(f64::INFINITY);
                } else {
                    (lo, x1, f1) = (x1, x2, f2);
                    x2 = lo + phi * (hi - lo);
                    f2 = cands.consider(at(x2), stats).unwrap_or(f64::INFINITY);
                }
            }
        }
    }
    let (t_best, f_best, sol) = cands.best;
    let report = RefineReport {
        initial_objective: f0,
        final_objective: f_best,
        initial_times_s: times.to_vec(),
        iterations,
        evaluations: cands.evaluations + penalised_evaluations,
    };
    Ok((t_best, report, Some(sol)))
}

/// Solve once at the initial times of a refinement, so that an infeasible
/// start is reported with its constraint named.
fn solve_first(
    setup: &Setup,
    times: &[f64],
    stats: &mut SolverStats,
) -> Result<min_snap::MinSnapSolution, PlanError> {
    let first = min_snap::solve(setup.problem, times, setup.req.t0_s)?;
    accumulate(stats, &first.stats);
    Ok(first)
}

/// The refinement of [`super::baseline`] (numerical gradients of the QP).
fn refine_reference(
    setup: &Setup,
    times: &[f64],
    stats: &mut SolverStats,
) -> Result<Refined, PlanError> {
    let (req, problem) = (setup.req, setup.problem);
    solve_first(setup, times, stats)?;
    let k_t = req.refine.k_t;
    let mut solves = Vec::new();
    let (t_new, report) = reference_refinement(times, &req.refine, |t| {
        let sol = min_snap::solve_inner(problem, t, req.t0_s, false).ok()?;
        solves.push(sol.stats);
        setup
            .time_scaling_ok(&sol.trajectory)
            .then(|| sol.cost.total + k_t * t.iter().sum::<f64>())
    })?;
    for s in &solves {
        accumulate(stats, s);
    }
    Ok((t_new, report, None))
}
