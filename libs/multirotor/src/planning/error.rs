//! Errors of the trajectory planner.

use serde::{Deserialize, Serialize};
use std::fmt;

/// The families of inequality constraints a request can add. Used to name
/// the violated constraint in [`PlanError::Infeasible`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstraintFamily {
    /// `‖v‖ ≤ v_max` (or `|v_x|, |v_y|, |v_z| ≤ v_max`) at the sample points.
    Velocity,
    /// `‖a‖ ≤ a_max` (or per axis) at the sample points.
    Acceleration,
    /// `m ‖a + g e_z‖ ≤ T_max` at the sample points.
    Thrust,
    /// Distance to the straight line between consecutive waypoints.
    Corridor,
    /// Axis-aligned workspace box on the position.
    WorkspaceBox,
}

impl ConstraintFamily {
    /// All families, in the order they are stacked into the QP.
    pub const ALL: [ConstraintFamily; 5] = [
        ConstraintFamily::Velocity,
        ConstraintFamily::Acceleration,
        ConstraintFamily::Thrust,
        ConstraintFamily::Corridor,
        ConstraintFamily::WorkspaceBox,
    ];

    /// The request field that introduces this family.
    pub fn field(self) -> &'static str {
        match self {
            ConstraintFamily::Velocity => "v_max_m_s",
            ConstraintFamily::Acceleration => "a_max_m_s2",
            ConstraintFamily::Thrust => "thrust",
            ConstraintFamily::Corridor => "corridor_half_width_m",
            ConstraintFamily::WorkspaceBox => "workspace_box",
        }
    }
}

impl fmt::Display for ConstraintFamily {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            ConstraintFamily::Velocity => "velocity bound",
            ConstraintFamily::Acceleration => "acceleration bound",
            ConstraintFamily::Thrust => "thrust bound",
            ConstraintFamily::Corridor => "corridor",
            ConstraintFamily::WorkspaceBox => "workspace box",
        };
        write!(f, "{name} ({})", self.field())
    }
}

fn list(families: &[ConstraintFamily]) -> String {
    families
        .iter()
        .map(|f| f.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why a plan could not be produced.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The request is malformed (the message names the field).
    #[error("invalid plan request: {0}")]
    InvalidRequest(String),
    /// The thrust bound cannot even carry the vehicle's weight.
    #[error(
        "thrust bound infeasible: max_thrust_n = {max_thrust_n} N is below the hover \
         weight m·g = {hover_n} N"
    )]
    ThrustBelowHover { max_thrust_n: f64, hover_n: f64 },
    /// A (fixed) waypoint lies outside the workspace box.
    #[error("workspace box infeasible: waypoint {index} at {p_m:?} m lies outside the box")]
    WaypointOutsideBox { index: usize, p_m: [f64; 3] },
    /// A boundary condition already violates a bound at the start or end.
    #[error("{family} infeasible: the {end} boundary condition violates it ({detail})")]
    BoundaryViolatesLimit {
        family: ConstraintFamily,
        end: &'static str,
        detail: String,
    },
    /// The QP is primal infeasible. `families` lists the constraint
    /// families that are infeasible on their own (with only the waypoint,
    /// continuity and boundary equalities); if none is, `jointly` is set
    /// and `families` lists every active family.
    #[error("{}", infeasible_message(families, *jointly))]
    Infeasible {
        families: Vec<ConstraintFamily>,
        jointly: bool,
    },
    /// The solver stopped without a solution or a certificate.
    #[error("QP solver failed: {0}")]
    Solver(String),
}

fn infeasible_message(families: &[ConstraintFamily], jointly: bool) -> String {
    if families.is_empty() {
        "infeasible: the waypoint, continuity and boundary equalities are inconsistent".into()
    } else if jointly {
        format!(
            "infeasible: the active constraints {} cannot be met together with the given \
             segment times (each alone is feasible); lengthen the segment times or relax a bound",
            list(families)
        )
    } else {
        format!(
            "infeasible: {} cannot be met with the given segment times; lengthen the segment \
             times or relax the bound",
            list(families)
        )
    }
}
