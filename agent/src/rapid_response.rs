//! The agent's side of rapid response (after the Quadcloud concept of robot first responders): what to do
//! with an [`Incident`]. A pure state machine, driven by the onboard loop.
//!
//! * Coordinator down (its liveliness token absent when the incident
//!   arrives): fly the stand-off positions now, on the local, anonymous
//!   formation rules — the [`standoff`] formation, with this robot a leader
//!   (every robot that heard the incident holds the same absolute
//!   information, so none needs a neighbour to place the centre).
//! * Coordinator up: it assigns the positions by CAPT and sends a
//!   synchronised line. Wait up to [`WAIT_S`] of simulation time for that
//!   `follow_trajectory` command; if none is received, fall back to the
//!   local rules as above.

use swarm_core::formation_shapes::{standoff, Shape};
use swarm_proto::operator::{CommandKind, FormationShape, Incident};

/// Simulation time to wait for the coordinator's line, s: its dispatch
/// starts the lines `coordinator::incident::LEAD_S` = 0.5 s after the
/// newest agent state, and the query of a few tens of robots takes
/// milliseconds.
pub const WAIT_S: f64 = 2.0;

#[derive(Debug, Clone, PartialEq)]
struct Pending {
    command: CommandKind,
    /// Wait for the coordinator's line (`false`: it was down, act at once).
    wait: bool,
    deadline: Option<f64>,
}

/// Incident handling of one agent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RapidResponse {
    pending: Option<Pending>,
    /// Incidents answered on the local rules / left to the coordinator.
    pub local: u32,
    pub by_coordinator: u32,
}

/// The formation command that flies `inc`'s stand-off positions, this
/// robot (`id`) a leader.
pub fn local_command(inc: &Incident, id: u32) -> Result<CommandKind, String> {
    let f = standoff(
        inc.building_min_m,
        inc.building_max_m,
        inc.standoff_m,
        inc.altitude_m,
    )
    .map_err(|e| format!("incident: {e}"))?;
    let Shape::RoundedRectangle { aspect, corner } = f.shape else {
        return Err("incident: the stand-off formation is not a rounded rectangle".into());
    };
    Ok(CommandKind::Formation {
        shape: FormationShape::RoundedRectangle,
        scale_m: f.scale_m,
        center_m: f.center_m.into(),
        yaw_rad: f.yaw_rad,
        aspect,
        corner,
        leaders: vec![id],
        path_to_m: None,
        speed_m_s: 1.0,
    })
}

impl RapidResponse {
    /// An incident arrived; `coordinator_alive` is the coordinator's
    /// liveliness at that moment.
    pub fn on_incident(
        &mut self,
        inc: &Incident,
        id: u32,
        coordinator_alive: bool,
    ) -> Result<(), String> {
        let command = local_command(inc, id)?;
        self.pending = Some(Pending {
            command,
            wait: coordinator_alive,
            deadline: None,
        });
        Ok(())
    }

    /// A `follow_trajectory` command was received: the coordinator has
    /// answered the pending incident.
    pub fn on_assignment(&mut self) {
        if self.pending.take().is_some() {
            self.by_coordinator += 1;
        }
    }

    /// At simulation time `t`: the local formation command, when it is due.
    pub fn poll(&mut self, t: f64) -> Option<CommandKind> {
        let p = self.pending.as_mut()?;
        if p.wait {
            let deadline = *p.deadline.get_or_insert(t + WAIT_S);
            if t < deadline {
                return None;
            }
        }
        self.local += 1;
        self.pending.take().map(|p| p.command)
    }

    /// Forget a pending incident (the operator's stop-class command wins
    /// over it); whether one was pending.
    pub fn cancel(&mut self) -> bool {
        self.pending.take().is_some()
    }

    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_proto::SCHEMA_VERSION;

    fn incident() -> Incident {
        Incident {
            schema: SCHEMA_VERSION,
            p_m: [2.0, -1.2, 0.0],
            building_min_m: [1.0, -1.0, 0.0],
            building_max_m: [3.0, 1.0, 1.2],
            standoff_m: 0.8,
            altitude_m: 1.6,
            radius_m: 0.15,
        }
    }

    #[test]
    fn without_a_coordinator_the_local_rules_start_at_once() {
        let mut r = RapidResponse::default();
        r.on_incident(&incident(), 4, false).unwrap();
        let Some(CommandKind::Formation {
            shape,
            scale_m,
            center_m,
            aspect,
            corner,
            leaders,
            ..
        }) = r.poll(10.0)
        else {
            panic!("expected the formation command")
        };
        assert_eq!(shape, FormationShape::RoundedRectangle);
        assert!((scale_m - 1.8).abs() < 1e-12);
        assert_eq!(center_m, [2.0, 0.0, 1.6]);
        assert!((aspect - 1.0).abs() < 1e-12 && (corner - 0.8 / 1.8).abs() < 1e-12);
        assert_eq!(leaders, vec![4]);
        assert_eq!((r.local, r.by_coordinator), (1, 0));
        assert_eq!(r.poll(11.0), None);
    }

    #[test]
    fn with_a_coordinator_wait_for_its_line_then_fall_back() {
        // the line arrives: no local response
        let mut r = RapidResponse::default();
        r.on_incident(&incident(), 0, true).unwrap();
        assert_eq!(r.poll(10.0), None);
        r.on_assignment();
        assert_eq!(r.poll(10.0 + WAIT_S + 1.0), None);
        assert_eq!((r.local, r.by_coordinator), (0, 1));
        // no line: local rules after WAIT_S
        let mut r = RapidResponse::default();
        r.on_incident(&incident(), 0, true).unwrap();
        assert_eq!(r.poll(10.0), None);
        assert_eq!(r.poll(10.0 + WAIT_S - 0.01), None);
        assert!(r.poll(10.0 + WAIT_S).is_some());
        assert_eq!((r.local, r.by_coordinator), (1, 0));
    }

    #[test]
    fn a_bad_incident_is_refused_with_its_reason() {
        let mut i = incident();
        i.building_max_m[0] = 0.0;
        let mut r = RapidResponse::default();
        let e = r.on_incident(&i, 0, false).unwrap_err();
        assert!(e.contains("stand-off"), "{e}");
        assert!(!r.is_pending());
    }
}
