//! The agent's queue of timed commands and the operator's priority rule.
//!
//! Commands come from two places, told apart by where they enter the agent
//! (no wire field):
//!
//! * [`Origin::Mission`]: the steps of the robot's own mission, read from
//!   the scenario file and queued with their times when the agent starts;
//! * [`Origin::Operator`]: every command that arrives over the network
//!   (`agent/{id}/command`, `agents/command`) while the agent runs, from an
//!   operator, the launcher or the coordinator's CAPT dispatch.
//!
//! **Priority rule.** When a *stop-class* command from the operator takes
//! effect — `land` or `hover` (the command set's hold; there is no separate
//! stop) — everything queued before it is dropped, mission steps and older
//! operator commands alike: only a command sent after it can make the robot
//! fly again. The agent's own health landing and hold drop the whole queue
//! the same way. Every entry carries the order in which it was queued
//! (`seq`), so "queued before" is exact even for a stop command that was
//! itself sent ahead with a time.

use swarm_proto::operator::CommandKind;

/// Who queued a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// A step of the robot's own mission (scenario file), queued at start.
    Mission,
    /// A command that arrived over the network while the agent runs.
    Operator,
}

impl Origin {
    pub fn as_str(&self) -> &'static str {
        match self {
            Origin::Mission => "mission",
            Origin::Operator => "operator",
        }
    }
}

/// One queued command.
#[derive(Debug, Clone, PartialEq)]
pub struct Queued {
    /// Simulation time at which it is due, s (`-∞`: at the next tick).
    pub at_s: f64,
    /// Order of queueing (0 for the first command queued).
    pub seq: u64,
    pub origin: Origin,
    pub command: CommandKind,
}

impl Queued {
    /// Whether this command wins over everything queued before it: a
    /// `land` or a `hover` (hold) from the operator.
    pub fn is_operator_stop(&self) -> bool {
        self.origin == Origin::Operator && is_stop_class(&self.command)
    }
}

/// The stop-class commands: `land` and `hover` (hold position).
pub fn is_stop_class(cmd: &CommandKind) -> bool {
    matches!(cmd, CommandKind::Land { .. } | CommandKind::Hover)
}

/// The short name of a command (its wire tag), for logs.
pub fn command_name(cmd: &CommandKind) -> &'static str {
    cmd.type_name()
}

/// Commands ordered by due time, then by order of queueing.
#[derive(Debug, Clone, Default)]
pub struct CommandQueue {
    entries: Vec<Queued>,
    next_seq: u64,
    /// Commands dropped by the priority rule or a health landing/hold.
    dropped: u64,
}

impl CommandQueue {
    /// A queue holding the mission's steps `(at_s, command)`.
    pub fn with_mission(steps: Vec<(f64, CommandKind)>) -> Self {
        let mut q = Self::default();
        for (at, cmd) in steps {
            q.push(at, Origin::Mission, cmd);
        }
        q
    }

    /// Queue `command`, due at `at_s` (after the entries due at the same time).
    pub fn push(&mut self, at_s: f64, origin: Origin, command: CommandKind) {
        let seq = self.next_seq;
        self.next_seq += 1;
        let pos = self.entries.partition_point(|q| q.at_s <= at_s);
        self.entries.insert(
            pos,
            Queued {
                at_s,
                seq,
                origin,
                command,
            },
        );
    }

    /// The next command, if it is due at `t` (s).
    pub fn front_due(&self, t: f64) -> Option<&Queued> {
        self.entries.first().filter(|q| q.at_s <= t + 1e-9)
    }

    /// Remove and return the next command, if it is due at `t` (s).
    pub fn pop_due(&mut self, t: f64) -> Option<Queued> {
        self.front_due(t)?;
        Some(self.entries.remove(0))
    }

    /// Drop every entry queued before `seq` (all entries for `u64::MAX`),
    /// keep the later ones, and return the dropped ones (counted).
    pub fn drop_queued_before(&mut self, seq: u64) -> Vec<Queued> {
        let (dropped, kept): (Vec<Queued>, Vec<Queued>) = std::mem::take(&mut self.entries)
            .into_iter()
            .partition(|q| q.seq < seq);
        self.entries = kept;
        self.dropped += dropped.len() as u64;
        dropped
    }

    /// Drop everything queued so far.
    pub fn drop_all(&mut self) -> Vec<Queued> {
        self.drop_queued_before(u64::MAX)
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Commands dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// `"formation@28.00s(mission), land@-(operator)"`: what was dropped, for logs.
pub fn describe(dropped: &[Queued]) -> String {
    dropped
        .iter()
        .map(|q| {
            let at = if q.at_s.is_finite() {
                format!("{:.2}s", q.at_s)
            } else {
                "now".to_string()
            };
            format!("{}@{at}({})", command_name(&q.command), q.origin.as_str())
        })
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn land() -> CommandKind {
        CommandKind::Land { duration_s: 2.0 }
    }

    fn takeoff() -> CommandKind {
        CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 2.0,
        }
    }

    #[test]
    fn entries_come_out_by_time_then_by_order_of_queueing() {
        let mut q = CommandQueue::with_mission(vec![(0.5, takeoff()), (28.0, land())]);
        q.push(f64::NEG_INFINITY, Origin::Operator, CommandKind::Hover);
        q.push(0.5, Origin::Operator, land());
        assert!(q.front_due(f64::NEG_INFINITY).is_some());
        let order: Vec<(u64, Origin)> = std::iter::from_fn(|| q.pop_due(100.0))
            .map(|e| (e.seq, e.origin))
            .collect();
        // the live hover first, then the two 0.5 s entries in queueing order
        assert_eq!(
            order,
            vec![
                (2, Origin::Operator),
                (0, Origin::Mission),
                (3, Origin::Operator),
                (1, Origin::Mission)
            ]
        );
        assert!(q.pop_due(100.0).is_none());
    }

    #[test]
    fn nothing_is_due_before_its_time() {
        let mut q = CommandQueue::with_mission(vec![(3.0, land())]);
        assert!(q.pop_due(2.99).is_none());
        assert_eq!(q.pop_due(3.0).map(|e| e.seq), Some(0));
    }

    #[test]
    fn dropping_before_a_stop_keeps_what_was_sent_after_it() {
        let mut q = CommandQueue::with_mission(vec![(18.0, CommandKind::Hover), (28.0, land())]);
        q.push(f64::NEG_INFINITY, Origin::Operator, land()); // seq 2
        q.push(40.0, Origin::Operator, takeoff()); // seq 3, sent after the land
        let stop = q.pop_due(26.8).expect("the live land is due");
        assert!(stop.is_operator_stop());
        let dropped = q.drop_queued_before(stop.seq);
        assert_eq!(
            dropped.iter().map(|e| e.seq).collect::<Vec<_>>(),
            vec![0, 1]
        );
        assert_eq!(q.dropped(), 2);
        assert_eq!(q.len(), 1);
        assert_eq!(q.pop_due(40.0).map(|e| e.seq), Some(3));
        assert_eq!(
            describe(&dropped),
            "hover@18.00s(mission), land@28.00s(mission)"
        );
        q.push(50.0, Origin::Operator, takeoff());
        assert_eq!(q.drop_all().len(), 1);
        assert!(q.is_empty());
        assert_eq!(q.dropped(), 3);
    }

    #[test]
    fn only_the_operators_land_and_hover_are_stop_class() {
        let e = |origin, command| Queued {
            at_s: 0.0,
            seq: 0,
            origin,
            command,
        };
        assert!(e(Origin::Operator, land()).is_operator_stop());
        assert!(e(Origin::Operator, CommandKind::Hover).is_operator_stop());
        assert!(!e(Origin::Mission, land()).is_operator_stop());
        assert!(!e(Origin::Mission, CommandKind::Hover).is_operator_stop());
        assert!(!e(Origin::Operator, takeoff()).is_operator_stop());
    }
}
