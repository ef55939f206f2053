//! Run statistics computed by the plant, which alone knows the truth:
//! estimation error (agent estimate minus truth at the same tick), tracking
//! error against the commanded path the plant derives from the scenario
//! ([`crate::commanded`], whatever the agent's mode) and against the
//! agent's own reported reference while its mode is `track`, per agent and
//! over the swarm (CONTRACT.md run summary).

use nalgebra::Vector3;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Default)]
pub struct AgentScore {
    pub ticks: u64,
    est_sq: f64,
    est_n: u64,
    track_sq: f64,
    track_n: u64,
    /// Largest distance to the commanded path, m.
    pub track_max_m: f64,
    reported_sq: f64,
    reported_n: u64,
    pub final_p: Vector3<f64>,
    pub final_mode: String,
    /// The agent's count of dropped queued commands (its telemetry).
    pub commands_dropped: u64,
    /// The agent's count of plans that missed their deadline (its telemetry).
    pub plans_missed: u64,
}

impl AgentScore {
    pub fn est_rmse(&self) -> f64 {
        rms(self.est_sq, self.est_n)
    }
    /// Against the commanded path.
    pub fn track_rmse(&self) -> f64 {
        rms(self.track_sq, self.track_n)
    }
    /// Against the agent's reported reference.
    pub fn reported_track_rmse(&self) -> f64 {
        rms(self.reported_sq, self.reported_n)
    }
}

fn rms(sum_sq: f64, n: u64) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (sum_sq / n as f64).sqrt()
    }
}

#[derive(Debug, Clone, Default)]
pub struct Scorer {
    pub agents: BTreeMap<u32, AgentScore>,
}

impl Scorer {
    /// Record one tick of one agent: its true position, its estimate and
    /// reported reference (telemetry), the commanded position (when a
    /// commanded motion runs) and its mode.
    pub fn record(
        &mut self,
        id: u32,
        truth: &Vector3<f64>,
        estimate: Option<&Vector3<f64>>,
        reference: Option<&Vector3<f64>>,
        commanded: Option<&Vector3<f64>>,
        mode: &str,
    ) {
        let a = self.agents.entry(id).or_default();
        a.ticks += 1;
        if let Some(e) = estimate {
            let d = (e - truth).norm_squared();
            if d.is_finite() {
                a.est_sq += d;
                a.est_n += 1;
            }
        }
        if let Some(c) = commanded {
            let d = (truth - c).norm();
            if d.is_finite() {
                a.track_sq += d * d;
                a.track_n += 1;
                a.track_max_m = a.track_max_m.max(d);
            }
        }
        if mode == "track" {
            if let Some(r) = reference {
                let d = (truth - r).norm_squared();
                if d.is_finite() {
                    a.reported_sq += d;
                    a.reported_n += 1;
                }
            }
        }
        a.final_p = *truth;
        if a.final_mode != mode {
            a.final_mode = mode.to_string();
        }
    }

    /// The agent reported `n` dropped queued commands so far.
    pub fn commands_dropped(&mut self, id: u32, n: u64) {
        let a = self.agents.entry(id).or_default();
        a.commands_dropped = a.commands_dropped.max(n);
    }

    /// The agent reported `n` plans that missed their deadline so far.
    pub fn plans_missed(&mut self, id: u32, n: u64) {
        let a = self.agents.entry(id).or_default();
        a.plans_missed = a.plans_missed.max(n);
    }

    /// RMS over all agents and ticks.
    pub fn est_rmse(&self) -> f64 {
        let (s, n) = self
            .agents
            .values()
            .fold((0.0, 0), |(s, n), a| (s + a.est_sq, n + a.est_n));
        rms(s, n)
    }

    /// RMS against the commanded paths over all agents and ticks.
    pub fn track_rmse(&self) -> f64 {
        let (s, n) = self
            .agents
            .values()
            .fold((0.0, 0), |(s, n), a| (s + a.track_sq, n + a.track_n));
        rms(s, n)
    }

    /// RMS against the agents' reported references over all agents and ticks.
    pub fn reported_track_rmse(&self) -> f64 {
        let (s, n) = self
            .agents
            .values()
            .fold((0.0, 0), |(s, n), a| (s + a.reported_sq, n + a.reported_n));
        rms(s, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_over_agents_and_ticks() {
        let mut s = Scorer::default();
        let z = Vector3::zeros();
        s.record(
            1,
            &z,
            Some(&Vector3::new(0.003, 0.0, 0.004)),
            Some(&Vector3::x()),
            Some(&Vector3::y()),
            "track",
        );
        let two = Vector3::y() * 2.0;
        s.record(
            2,
            &z,
            Some(&Vector3::zeros()),
            Some(&Vector3::x()),
            Some(&two),
            "hover",
        );
        s.record(2, &z, None, Some(&Vector3::x()), None, "track");
        // est: sqrt((0.005² + 0)/2) over the ticks with an estimate
        assert!((s.est_rmse() - (0.005f64.powi(2) / 2.0).sqrt()).abs() < 1e-15);
        // commanded: every tick with a commanded point, whatever the mode
        assert!((s.track_rmse() - 2.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(
            (s.agents[&1].track_max_m, s.agents[&2].track_max_m),
            (1.0, 2.0)
        );
        // reported: the ticks in `track` with a reference
        assert!((s.reported_track_rmse() - 1.0).abs() < 1e-15);
        assert!((s.agents[&2].reported_track_rmse() - 1.0).abs() < 1e-15);
        let mut none = Scorer::default();
        none.record(3, &z, None, Some(&Vector3::x()), None, "hover");
        assert!(none.track_rmse().is_nan() && none.reported_track_rmse().is_nan());
    }

    #[test]
    fn the_agents_counters_are_their_latest_totals() {
        // telemetry carries running totals; a late or reordered answer with
        // a smaller one does not lower them
        let mut s = Scorer::default();
        s.plans_missed(4, 1);
        s.plans_missed(4, 2);
        s.plans_missed(4, 1);
        s.commands_dropped(4, 3);
        assert_eq!(
            (s.agents[&4].plans_missed, s.agents[&4].commands_dropped),
            (2, 3)
        );
        assert_eq!(s.agents[&4].ticks, 0, "counters are not ticks");
    }
}
