//! Operator → agent commands on `swarm/{ns}/agent/{id}/command` or, for all
//! agents, `swarm/{ns}/agents/command`. A command with `at_t` is queued and
//! executed when the agent's simulation time reaches it (so a mission sent
//! ahead runs deterministically in lockstep); without it, at the next tick.

use crate::trajectory::Trajectory;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentCommand {
    pub schema: u16,
    /// Simulation time at which to execute, s; `None` means now.
    pub at_t: Option<f64>,
    pub command: CommandKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum CommandKind {
    /// Climb vertically from the current position to `height_m` above it.
    Takeoff { height_m: f64, duration_s: f64 },
    /// Descend vertically to the ground and stop the rotors.
    Land { duration_s: f64 },
    /// Fly a rest-to-rest straight line to `p`.
    GoTo {
        p: [f64; 3],
        yaw: f64,
        duration_s: f64,
    },
    /// Hold the current position.
    Hover,
    /// Follow a trajectory (its `t0_s` is simulation time).
    FollowTrajectory { trajectory: Trajectory },
    /// Horizontal circle about `center`, starting at `center + (r, 0, 0)`,
    /// entered and left with a smooth speed ramp of `ramp_s`.
    Circle {
        center: [f64; 3],
        radius_m: f64,
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    },
    /// Figure eight `x = a sin(ωs)`, `y = b sin(2ωs)` about `center` (starts at the centre).
    FigureEight {
        center: [f64; 3],
        size_m: [f64; 2],
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    },
    /// Fly a minimum-snap trajectory (Mellinger & Kumar 2011) from the
    /// current reference point through `waypoints` (absolute positions),
    /// starting with the current reference's velocity, acceleration and
    /// jerk (at rest when hovering) and ending at rest. Segment times come
    /// from `v_max_m_s` and `a_max_m_s2`, which (with the optional thrust
    /// bound) are imposed at the planner's sample points. The agent rejects
    /// the command and keeps its reference if planning fails or the plan's
    /// feed-forward rotor speeds exceed the vehicle's limit.
    FlyWaypoints {
        waypoints: Vec<CommandWaypoint>,
        v_max_m_s: f64,
        a_max_m_s2: f64,
        /// Collective-thrust bound as a fraction of the vehicle's maximum
        /// `4 k_eta Ω_max²` (in (0, 1]); `None`: no thrust constraint.
        #[serde(default)]
        max_thrust_fraction: Option<f64>,
        /// Refine the segment times by minimising snap cost + time penalty.
        #[serde(default)]
        refine_times: bool,
    },
    /// Fly in formation: every agent runs the anonymous,
    /// neighbour-relative formation behaviour. Agents listed in `leaders`
    /// carry the absolute reference (`center_m`, or the straight path from
    /// `center_m` to `path_to_m` at `speed_m_s`); the others use only
    /// neighbour messages and their own estimate.
    Formation {
        shape: FormationShape,
        /// Size of the shape, m (circle/sphere radius, half side of the
        /// square, circumradius of the hexagon, half length of the line,
        /// x semi-axis of the ellipse).
        scale_m: f64,
        /// Centre, world, m (used by leaders only).
        center_m: [f64; 3],
        /// Rotation of the shape about world z, rad.
        #[serde(default)]
        yaw_rad: f64,
        /// Ellipse and rounded rectangle: y semi-axis (half side) over x.
        #[serde(default = "default_aspect")]
        aspect: f64,
        /// Rounded rectangle only: corner radius over `scale_m`, in
        /// `[0, min(1, aspect)]`.
        #[serde(default)]
        corner: f64,
        /// Ids of the leaders (empty: keep the current roles).
        #[serde(default)]
        leaders: Vec<u32>,
        /// Leaders fly the centre from `center_m` to this point, m.
        #[serde(default)]
        path_to_m: Option<[f64; 3]>,
        /// Cruise speed of that path, m/s.
        #[serde(default = "default_formation_speed")]
        speed_m_s: f64,
    },
    /// Pass a slot by rolling (Mellinger, Michael & Kumar 2012: approach on
    /// a trajectory, then a planned-attitude segment, then recovery to
    /// hover): from the current hover point a trajectory brings the vehicle
    /// to the entry state of the roll, computed so that the open-loop
    /// ballistic flight under the planned attitude and thrust passes
    /// `through_m` at the middle of the hold, horizontally at `speed_m_s`
    /// along the horizontal direction from the hover point to `through_m`.
    RollPass(RollPass),
}

impl CommandKind {
    /// The command's `type` tag on the wire (and in scenario files).
    pub fn type_name(&self) -> &'static str {
        match self {
            CommandKind::Takeoff { .. } => "takeoff",
            CommandKind::Land { .. } => "land",
            CommandKind::GoTo { .. } => "go_to",
            CommandKind::Hover => "hover",
            CommandKind::FollowTrajectory { .. } => "follow_trajectory",
            CommandKind::Circle { .. } => "circle",
            CommandKind::FigureEight { .. } => "figure_eight",
            CommandKind::FlyWaypoints { .. } => "fly_waypoints",
            CommandKind::Formation { .. } => "formation",
            CommandKind::RollPass(_) => "roll_pass",
        }
    }
}

/// Parameters of [`CommandKind::RollPass`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RollPass {
    /// Point passed at the middle of the hold (the slot's centre), m.
    pub through_m: [f64; 3],
    /// Horizontal speed there, m/s.
    pub speed_m_s: f64,
    /// Planned roll about the direction of travel (sign: right-handed about it), rad.
    pub roll_rad: f64,
    /// Duration of the roll-up (and of the roll back to level), s.
    pub rise_s: f64,
    /// Duration held at `roll_rad`, s.
    pub hold_s: f64,
    /// Duration of the approach trajectory from the hover point, s.
    pub approach_s: f64,
}

/// One waypoint of [`CommandKind::FlyWaypoints`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandWaypoint {
    /// Position, m (world frame).
    pub p_m: [f64; 3],
    /// Yaw, rad; `None` leaves it free (continuity only).
    #[serde(default)]
    pub yaw_rad: Option<f64>,
}

fn default_aspect() -> f64 {
    0.5
}

fn default_formation_speed() -> f64 {
    1.0
}

/// The shapes of [`CommandKind::Formation`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FormationShape {
    Circle,
    Ellipse,
    Line,
    Square,
    Hexagon,
    /// 3-D shell (sphere).
    Sphere,
    /// Rectangle (half sides `scale_m`, `aspect · scale_m`) with rounded
    /// corners (radius `corner · scale_m`).
    RoundedRectangle,
}

impl std::str::FromStr for FormationShape {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "circle" => Self::Circle,
            "ellipse" => Self::Ellipse,
            "line" => Self::Line,
            "square" => Self::Square,
            "hexagon" => Self::Hexagon,
            "sphere" | "shell" => Self::Sphere,
            "rounded_rectangle" => Self::RoundedRectangle,
            _ => {
                return Err(format!(
                    "unknown shape '{s}' (circle, ellipse, line, square, hexagon, sphere, rounded_rectangle)"
                ))
            }
        })
    }
}

/// An incident report on `swarm/{ns}/incident` (the rapid-response
/// team, Quadcloud): the swarm takes positions around `building` at the
/// horizontal stand-off distance `standoff_m`, at `altitude_m`. With the
/// coordinator up, it assigns the positions by CAPT and sends each agent
/// its synchronised line; without it (or if no line arrives within the
/// agents' wait), every agent flies the stand-off formation on the local,
/// anonymous rules (`docs/formation.md`, "Rapid response").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Incident {
    pub schema: u16,
    /// Where the incident was reported, world, m.
    pub p_m: [f64; 3],
    /// The building's box (a world box of the scenario), world, m.
    pub building_min_m: [f64; 3],
    pub building_max_m: [f64; 3],
    /// Horizontal distance of the positions from the walls, m.
    pub standoff_m: f64,
    /// Altitude of the positions, m (above the roof line, so that the
    /// straight paths to them clear the building).
    pub altitude_m: f64,
    /// Robot radius `R` for the CAPT separation guarantee, m.
    pub radius_m: f64,
}
