//! The mission of a scenario: timed steps, each either an operator command
//! for the addressed agents ([`AgentAction`]: the wire's [`CommandKind`]
//! itself, with positions optionally relative to each agent's start) or a
//! step the launcher runs ([`LauncherStep`]: CAPT dispatch, process
//! control, incidents).
//!
//! The file format is the flat table of `docs/SCENARIOS.md`:
//! `action = { type = "circle", center_m = [...], radius_m = ..., relative = true }`.
//! It differs from the wire command only in `relative`, in `center_m` for
//! the wire's `center` (circle, figure eight) and in the defaults `yaw = 0`
//! (go to) and `ramp_s = 1` (circle, figure eight). Unknown keys are errors
//! that name the key.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use swarm_proto::operator::CommandKind;
use toml::{Table, Value};

/// Which agents a mission step addresses: `"all"` or a list of ids.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum AgentSelector {
    Named(String),
    Ids(Vec<u32>),
}

impl Default for AgentSelector {
    fn default() -> Self {
        AgentSelector::Named("all".into())
    }
}

impl AgentSelector {
    pub fn includes(&self, id: u32) -> bool {
        match self {
            AgentSelector::Named(_) => true,
            AgentSelector::Ids(v) => v.contains(&id),
        }
    }
}

/// One step of the mission.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MissionStep {
    /// Simulation time of the step, s.
    pub at_s: f64,
    /// Who receives an agent action (launcher steps ignore it).
    #[serde(default)]
    pub agents: AgentSelector,
    pub action: MissionAction,
}

/// What a mission step does.
#[derive(Debug, Clone, PartialEq)]
pub enum MissionAction {
    /// Sent to the addressed agents as an operator command.
    Agent(AgentAction),
    /// Run by the launcher, not by the agents.
    Launcher(LauncherStep),
}

/// An operator command of the mission. With `relative`, its positions
/// (`go_to.p`, the `center` of a circle or figure eight, the waypoints of
/// `fly_waypoints`, `roll_pass.through_m`) are offsets from each agent's
/// start; [`AgentAction::command_from`] resolves them.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentAction {
    pub command: CommandKind,
    pub relative: bool,
}

/// The steps the launcher runs at the plant's simulation time; the step's
/// `agents` is ignored.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum LauncherStep {
    /// Read the live agents' states, ask the coordinator's CAPT service
    /// (Turpin, Michael & Kumar 2014) to assign them to `goals_m`
    /// (absolute, m) and send each its synchronised straight line, starting
    /// `lead_s` seconds of simulation time later. Every live multirotor
    /// agent in `hover` or `track` mode takes part.
    Capt {
        goals_m: Vec<[f64; 3]>,
        /// Robot radius `R` of the CAPT separation guarantee, m.
        radius_m: f64,
        /// Speed limit, m/s (the coordinator's default without it).
        #[serde(default)]
        v_max_m_s: Option<f64>,
        /// Simulation time between the query and the common start, s.
        #[serde(default = "default_capt_lead")]
        lead_s: f64,
    },
    /// SIGKILL the agent processes `ids` (their exit does not count as a
    /// run failure).
    KillAgents { ids: Vec<u32> },
    /// Start the agent processes `ids` (vehicles with `spawn = false`, or
    /// killed ones).
    StartAgents { ids: Vec<u32> },
    /// An operator's incident report at `p_m` (rapid response). The
    /// building is the world box nearest to `p_m`; the swarm takes
    /// positions `standoff_m` from its walls at `altitude_m` (by the
    /// coordinator's CAPT when it is up, else on the local rules).
    Incident {
        p_m: [f64; 3],
        standoff_m: f64,
        altitude_m: f64,
        /// Robot radius for the CAPT separation guarantee, m.
        #[serde(default = "default_incident_radius")]
        radius_m: f64,
    },
}

fn default_capt_lead() -> f64 {
    1.0
}

fn default_incident_radius() -> f64 {
    0.15
}

/// The `type`s of the launcher's steps.
const LAUNCHER_TYPES: [&str; 4] = ["capt", "kill_agents", "start_agents", "incident"];
/// The `type`s of agent actions; the first five take `relative`.
const AGENT_TYPES: [&str; 9] = [
    "go_to",
    "circle",
    "figure_eight",
    "fly_waypoints",
    "roll_pass",
    "takeoff",
    "land",
    "hover",
    "formation",
];
/// Scenario default of `ramp_s` (circle, figure eight), s.
const DEFAULT_RAMP_S: f64 = 1.0;

impl AgentAction {
    /// The command for an agent that started at `start_m` (world, m): with
    /// `relative`, each position of the command plus `start_m`.
    pub fn command_from(&self, start_m: [f64; 3]) -> CommandKind {
        let mut c = self.command.clone();
        if !self.relative {
            return c;
        }
        let add = |p: &mut [f64; 3]| {
            for (x, s) in p.iter_mut().zip(start_m) {
                *x += s;
            }
        };
        match &mut c {
            CommandKind::GoTo { p, .. } => add(p),
            CommandKind::Circle { center, .. } | CommandKind::FigureEight { center, .. } => {
                add(center)
            }
            CommandKind::FlyWaypoints { waypoints, .. } => {
                waypoints.iter_mut().for_each(|w| add(&mut w.p_m))
            }
            CommandKind::RollPass(r) => add(&mut r.through_m),
            _ => {}
        }
        c
    }

    /// The action's `type` in the scenario file.
    pub fn type_name(&self) -> &'static str {
        self.command.type_name()
    }

    /// Whether the command's `type` takes `relative`.
    fn takes_relative(command: &CommandKind) -> bool {
        matches!(
            command,
            CommandKind::GoTo { .. }
                | CommandKind::Circle { .. }
                | CommandKind::FigureEight { .. }
                | CommandKind::FlyWaypoints { .. }
                | CommandKind::RollPass(_)
        )
    }

    /// The scenario's table of this action (the inverse of [`Self::from_table`]).
    fn to_table(&self) -> Result<Table, String> {
        let mut t = Table::try_from(&self.command).map_err(|e| e.to_string())?;
        if let Some(c) = t.remove("center") {
            t.insert("center_m".into(), c);
        }
        if Self::takes_relative(&self.command) {
            t.insert("relative".into(), Value::Boolean(self.relative));
        }
        Ok(t)
    }

    /// Read an agent action of type `kind` from its scenario table (with
    /// its `type`).
    fn from_table(kind: &str, mut t: Table) -> Result<Self, String> {
        let given: Vec<String> = t.keys().cloned().collect();
        let relative = if AGENT_TYPES[..5].contains(&kind) {
            match t.remove("relative") {
                None => false,
                Some(Value::Boolean(b)) => b,
                Some(v) => return Err(format!("`{kind}`: relative must be a boolean, got {v}")),
            }
        } else {
            false
        };
        if matches!(kind, "circle" | "figure_eight") {
            if t.contains_key("center") {
                return Err(unknown_key(kind, "center"));
            }
            let c = t
                .remove("center_m")
                .ok_or_else(|| format!("`{kind}`: missing field `center_m`"))?;
            t.insert("center".into(), c);
            t.entry("ramp_s").or_insert(Value::Float(DEFAULT_RAMP_S));
        }
        if kind == "go_to" {
            t.entry("yaw").or_insert(Value::Float(0.0));
        }
        let command = CommandKind::deserialize(Value::Table(t))
            .map_err(|e| format!("`{kind}`: {}", e.message()))?;
        let action = AgentAction { command, relative };
        let known = action.to_table()?;
        match given.iter().find(|k| !known.contains_key(k.as_str())) {
            Some(k) => Err(unknown_key(kind, k)),
            None => Ok(action),
        }
    }
}

fn unknown_key(kind: &str, key: &str) -> String {
    format!("unknown field `{key}` in a `{kind}` action (docs/SCENARIOS.md lists its fields)")
}

impl MissionAction {
    /// The agent action, `None` for a launcher step.
    pub fn agent(&self) -> Option<&AgentAction> {
        match self {
            MissionAction::Agent(a) => Some(a),
            MissionAction::Launcher(_) => None,
        }
    }

    /// The launcher step, `None` for an agent action.
    pub fn launcher(&self) -> Option<&LauncherStep> {
        match self {
            MissionAction::Agent(_) => None,
            MissionAction::Launcher(l) => Some(l),
        }
    }

    fn from_table(t: Table) -> Result<Self, String> {
        let kind = match t.get("type") {
            Some(Value::String(s)) => s.clone(),
            Some(v) => return Err(format!("action type must be a string, got {v}")),
            None => return Err("missing field `type`".into()),
        };
        if LAUNCHER_TYPES.contains(&kind.as_str()) {
            return LauncherStep::deserialize(Value::Table(t))
                .map(MissionAction::Launcher)
                .map_err(|e| format!("`{kind}`: {}", e.message()));
        }
        if !AGENT_TYPES.contains(&kind.as_str()) {
            let all: Vec<String> = AGENT_TYPES
                .iter()
                .chain(&LAUNCHER_TYPES)
                .map(|k| format!("`{k}`"))
                .collect();
            return Err(format!(
                "unknown action type `{kind}`, expected one of {}",
                all.join(", ")
            ));
        }
        AgentAction::from_table(&kind, t).map(MissionAction::Agent)
    }
}

impl<'de> Deserialize<'de> for MissionAction {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        MissionAction::from_table(Table::deserialize(d)?).map_err(D::Error::custom)
    }
}

impl Serialize for MissionAction {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::Error as _;
        match self {
            MissionAction::Launcher(l) => l.serialize(s),
            MissionAction::Agent(a) => a.to_table().map_err(S::Error::custom)?.serialize(s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use std::fmt::Write;
    use std::path::Path;

    const HEAD: &str = "name = \"t\"\nduration_s = 5.0\n[[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\np = [1.0, 2.0, 0.0]\n";

    fn with_action(action: &str) -> Result<Scenario, String> {
        let text = format!("{HEAD}[[mission]]\nat_s = 1.0\naction = {action}\n");
        Scenario::from_toml(&text, Path::new("t.toml")).map_err(|e| e.to_string())
    }

    /// Every shipped scenario's commands, per vehicle, as the agent queues
    /// them; `deploy/scenarios` (one line per command).
    fn shipped_commands(reparse: bool) -> String {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
        let mut paths: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        paths.sort();
        let mut out = String::new();
        for p in paths {
            let mut sc = Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            if reparse {
                // the launcher hands its children this serialised copy
                let text = toml::to_string_pretty(&sc).unwrap();
                let back = Scenario::from_toml(&text, &p).unwrap_or_else(|e| panic!("{e}"));
                assert_eq!(back, sc, "{}", p.display());
                sc = back;
            }
            let file = p.file_name().unwrap().to_string_lossy().to_string();
            for v in &sc.vehicles {
                for (t, c) in sc.commands_for(v) {
                    writeln!(out, "{file} {} {t:?} {c:?}", v.id).unwrap();
                }
            }
        }
        out
    }

    #[test]
    fn shipped_scenarios_give_the_commands_they_gave_before_and_round_trip() {
        // Recorded from the agent's former conversion of the scenario's own
        // action type (agent/src/onboard.rs at b117a91); the scenarios
        // shipped since (circle-wind, hover-gust, minsnap-refined,
        // hover-six) were added from this loader, the earlier lines unchanged.
        let before = include_str!("../testdata/shipped_mission_commands.txt");
        assert!(shipped_commands(false) == before, "commands changed");
        assert!(
            shipped_commands(true) == before,
            "commands changed by the round trip"
        );
    }

    #[test]
    fn relative_positions_are_offsets_from_the_start() {
        let sc = with_action(
            "{ type = \"fly_waypoints\", waypoints = [{ p_m = [0.5, 0.0, 1.0] }], v_max_m_s = 1.0, a_max_m_s2 = 2.0, relative = true }",
        )
        .unwrap();
        let mut commands = sc.commands_for(&sc.vehicles[0]);
        assert_eq!(commands.len(), 1);
        let (t, c) = commands.remove(0);
        assert_eq!(t, 1.0);
        let CommandKind::FlyWaypoints { waypoints, .. } = c else {
            panic!("{c:?}")
        };
        assert_eq!(waypoints[0].p_m, [1.5, 2.0, 1.0]);
        let sc = with_action(
            "{ type = \"circle\", center_m = [0.0, 0.0, 1.0], radius_m = 1.0, period_s = 4.0, laps = 1.0, relative = true }",
        )
        .unwrap();
        let a = sc.mission[0].action.agent().unwrap();
        assert_eq!(
            a.command_from([1.0, 2.0, 0.0]),
            CommandKind::Circle {
                center: [1.0, 2.0, 1.0],
                radius_m: 1.0,
                period_s: 4.0,
                laps: 1.0,
                ramp_s: DEFAULT_RAMP_S,
            }
        );
        let absolute = AgentAction {
            relative: false,
            ..a.clone()
        };
        assert_eq!(absolute.command_from([1.0, 2.0, 0.0]), absolute.command);
    }

    #[test]
    fn unknown_keys_are_named_errors() {
        for (action, key) in [
            ("{ type = \"takeoff\", height_m = 1.0, duration_s = 2.0, speed = 1.0 }", "speed"),
            ("{ type = \"takeoff\", height_m = 1.0, duration_s = 2.0, relative = true }", "relative"),
            ("{ type = \"circle\", center = [0.0, 0.0, 1.0], radius_m = 1.0, period_s = 4.0, laps = 1.0 }", "center"),
            ("{ type = \"kill_agents\", ids = [0], when = 2.0 }", "when"),
            ("{ type = \"capt\", goals_m = [[0.0, 0.0, 1.0]], radius_m = 0.1, relative = true }", "relative"),
        ] {
            let e = with_action(action).unwrap_err();
            assert!(e.contains(&format!("unknown field `{key}`")) && e.contains("t.toml"), "{action}: {e}");
        }
        let e = with_action("{ type = \"follow_trajectory\" }").unwrap_err();
        assert!(e.contains("unknown action type `follow_trajectory`"), "{e}");
        let e =
            with_action("{ type = \"go_to\", p = [0.0, 0.0, 1.0], duration_s = 0.0 }").unwrap_err();
        assert!(
            e.contains("mission[0] (go_to): duration_s must be > 0"),
            "{e}"
        );
    }
}
