//! Trajectory planning in the flat outputs.
//!
//! * [`min_snap`] — minimum-snap piecewise polynomials through waypoints
//!   (Mellinger & Kumar, ICRA 2011) as a QP solved with Clarabel, with the
//!   equality-only case in closed form (Richter, Bry & Roy, ISRR 2013).
//! * [`time_allocation`] — initial segment times and their scaling onto
//!   the limits; [`minco`] — their refinement by minimising
//!   `J(T) + k_T Σ T_i` with closed-form gradients in linear time
//!   (MINCO, Wang, Gao et al., T-RO 2022); [`baseline`] — the
//!   numerical-gradient refinement it replaced, kept as the reference.
//! * [`plan`] / [`PlanRequest`] / [`PlanResult`] — the request/response
//!   API (serde; usable from an agent command or a CLI).
//! * [`sample_trajectory`] — samples `(t, p, v, a, thrust)` for plotting.
//! * [`roll_pass`] — passing a slot by rolling: approach trajectory,
//!   planned attitude segment, recovery (Mellinger, Michael & Kumar 2012).
//! * [`fly`] — the agent's "fly through these waypoints" plan (from the
//!   current reference state) and the per-rotor check of a plan.
//!
//! Everything here is pure: no I/O, no clocks, no Zenoh.

pub mod baseline;
mod basis;
pub mod error;
pub mod fly;
pub mod limit_penalty;
pub mod min_snap;
pub mod minco;
mod node_qp;
pub mod request;
pub mod roll_pass;
pub mod sample;
pub mod time_allocation;

#[cfg(test)]
mod tests;

pub use error::{ConstraintFamily, PlanError};
pub use fly::{plan_from_reference, rotor_check, FlyError, FlyOptions, RotorCheck};
pub use min_snap::{
    BoundaryConditions, BoxBounds, Cost, EndpointState, LimitNorm, SolveMethod, SolverChoice,
    SolverStats, ThrustLimit,
};
pub use request::{plan, LimitMode, PlanRequest, PlanResult, Waypoint};
pub use sample::{sample_trajectory, TrajectorySample};
pub use time_allocation::{RefineOptions, RefineReport};
