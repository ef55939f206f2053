//! Which agent departures the scenario asked for: its `kill_agents` steps
//! (run by the launcher, `docs/SCENARIOS.md`). A departure that no step
//! explains is a lost robot (CONTRACT.md, "Onboard compute and run
//! outcome"). Pure bookkeeping: the node supplies ids and times.

use swarm_core::scenario::{LauncherStep, Scenario};

/// The `kill_agents` steps not yet matched by a departure.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AskedDepartures {
    /// `(at_s, id)`: agent `id` is to be killed at simulation time `at_s`, s.
    pending: Vec<(f64, u32)>,
}

impl AskedDepartures {
    /// The kill steps of `scenario`.
    pub fn of(scenario: &Scenario) -> Self {
        let pending = scenario
            .mission
            .iter()
            .filter_map(|m| match m.action.launcher()? {
                LauncherStep::KillAgents { ids } => Some(ids.iter().map(move |id| (m.at_s, *id))),
                _ => None,
            })
            .flatten()
            .collect();
        Self { pending }
    }

    /// Agent `id` left at simulation time `t_s`: whether a kill step due by
    /// then asked for it (the launcher kills once the plant's clock has
    /// passed the step's time, so the departure never comes before it).
    /// The earliest such step is used up.
    pub fn asked(&mut self, id: u32, t_s: f64) -> bool {
        let due = self
            .pending
            .iter()
            .enumerate()
            .filter(|(_, (at, who))| *who == id && *at <= t_s + 1e-9)
            .min_by(|a, b| a.1 .0.total_cmp(&b.1 .0))
            .map(|(i, _)| i);
        match due {
            Some(i) => {
                self.pending.swap_remove(i);
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kill_steps_of_a_scenario_file_are_read() {
        let text = "name = \"k\"\nduration_s = 30.0\n\
            [[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\n\
            [[vehicles]]\nid = 3\nvehicle = \"crazyflie\"\n\
            [[mission]]\nat_s = 0.5\naction = { type = \"takeoff\", height_m = 1.0, duration_s = 2.0 }\n\
            [[mission]]\nat_s = 16.0\naction = { type = \"kill_agents\", ids = [3, 0] }\n";
        let sc = Scenario::from_toml(text, std::path::Path::new("k.toml")).unwrap();
        let d = AskedDepartures::of(&sc);
        assert_eq!(d.pending, vec![(16.0, 3), (16.0, 0)]);
    }

    #[test]
    fn only_a_due_kill_step_explains_a_departure_and_only_once() {
        let mut d = AskedDepartures {
            pending: vec![(16.0, 3), (16.0, 7), (30.0, 3)],
        };
        assert!(!d.asked(3, 10.0), "before its step");
        assert!(!d.asked(5, 20.0), "never asked for");
        assert!(d.asked(3, 16.2));
        assert!(
            !d.asked(3, 20.0),
            "the step is used up; the next is at 30 s"
        );
        assert!(d.asked(3, 31.0));
        assert!(d.asked(7, 40.0));
        assert!(!d.asked(7, 41.0));
    }
}
