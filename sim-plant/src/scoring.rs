//! Run statistics computed by the plant, which alone knows the truth:
//! estimation error (agent estimate minus truth at the same tick), tracking
//! error (truth minus the agent's reference while its mode is `track`), per
//! agent and over the swarm (CONTRACT.md run summary).

use nalgebra::Vector3;
use std::collections::BTreeMap;

#[derive(Debug, Clone, Default)]
pub struct AgentScore {
    pub ticks: u64,
    est_sq: f64,
    est_n: u64,
    track_sq: f64,
    track_n: u64,
    pub track_max_m: f64,
    pub final_p: Vector3<f64>,
    pub final_mode: String,
    /// The agent's count of dropped queued commands (its telemetry).
    pub commands_dropped: u64,
}

impl AgentScore {
    pub fn est_rmse(&self) -> f64 {
        rms(self.est_sq, self.est_n)
    }
    pub fn track_rmse(&self) -> f64 {
        rms(self.track_sq, self.track_n)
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
    /// Record one tick of one agent.
    pub fn record(
        &mut self,
        id: u32,
        truth: &Vector3<f64>,
        estimate: Option<&Vector3<f64>>,
        reference: Option<&Vector3<f64>>,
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
        if mode == "track" {
            if let Some(r) = reference {
                let d = (truth - r).norm();
                if d.is_finite() {
                    a.track_sq += d * d;
                    a.track_n += 1;
                    a.track_max_m = a.track_max_m.max(d);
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

    /// RMS over all agents and ticks.
    pub fn est_rmse(&self) -> f64 {
        let (s, n) = self
            .agents
            .values()
            .fold((0.0, 0), |(s, n), a| (s + a.est_sq, n + a.est_n));
        rms(s, n)
    }

    pub fn track_rmse(&self) -> f64 {
        let (s, n) = self
            .agents
            .values()
            .fold((0.0, 0), |(s, n), a| (s + a.track_sq, n + a.track_n));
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
            "track",
        );
        s.record(2, &z, Some(&Vector3::zeros()), Some(&Vector3::x()), "hover");
        // est: sqrt((0.005² + 0)/2); track only the tracking tick
        assert!((s.est_rmse() - (0.005f64.powi(2) / 2.0).sqrt()).abs() < 1e-15);
        assert!((s.track_rmse() - 1.0).abs() < 1e-15);
        assert!(s.agents[&2].track_rmse().is_nan());
        assert_eq!(s.agents[&1].track_max_m, 1.0);
    }
}
