//! Time stamps and out-of-sequence (late) measurements: the state history,
//! the measurement buffer and the replay.
//!
//! # Time stamps and late measurements
//!
//! The filter keeps a ring buffer of IMU nodes `(t, IMU sample, x̂, P)` — the
//! posterior at each IMU time — spanning at most [`UkfConfig::history_s`](super::UkfConfig::history_s)
//! (default 0.5 s, and at most `history_s · max_imu_rate_hz + 2` nodes, so the
//! memory is fixed at construction: ≈2.2 kB per node, ≈1.1 MB by default), and
//! a sorted buffer of the measurements inside that window. A measurement with
//! stamp `t_m` inside the interval `(t_{k−1}, t_k]` is fused by restoring node
//! `k−1`, propagating to `t_m`, updating, and re-propagating through all later
//! IMU intervals while re-fusing the buffered measurements in time order. A
//! measurement older than the oldest node is rejected and counted
//! (`rejected_too_old`); one stamped after the latest IMU sample is held and
//! fused when the IMU passes its stamp. Gate decisions are made once, on first
//! fusion, and kept on replay (so counters stay meaningful and the replayed
//! trajectory equals in-order processing exactly).

use nalgebra::{UnitQuaternion, Vector3};

use super::model::{Cov, ImuInput, NominalState};
use super::update::Sensor;
use super::{sensor_index, EstimationError, MeasOutcome, RecoveryReport, Ukf, T_EPS};

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum MeasKind {
    Mocap {
        p: Vector3<f64>,
        q: UnitQuaternion<f64>,
    },
    Gps {
        p: Vector3<f64>,
        v: Vector3<f64>,
    },
    Baro {
        z: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Status {
    Pending,
    Accepted,
    Rejected,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct BufferedMeas {
    pub(super) t: f64,
    pub(super) kind: MeasKind,
    pub(super) status: Status,
    pub(super) nis: f64,
}

impl BufferedMeas {
    pub(super) fn sensor(&self) -> Sensor {
        match self.kind {
            MeasKind::Mocap { .. } => Sensor::Mocap,
            MeasKind::Gps { .. } => Sensor::Gps,
            MeasKind::Baro { .. } => Sensor::Baro,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Node {
    pub(super) t: f64,
    pub(super) imu: ImuInput,
    pub(super) x: NominalState,
    pub(super) p: Cov,
}

impl Ukf {
    pub(super) fn push_meas(&mut self, m: BufferedMeas) -> Result<MeasOutcome, EstimationError> {
        let sensor = m.sensor();
        self.stats.sensor_mut(sensor).received += 1;
        if !self.initialised {
            if self.try_init(&m)? {
                self.stats.sensor_mut(sensor).fused += 1;
                return Ok(MeasOutcome::Initialised);
            }
            self.stats.sensor_mut(sensor).before_init += 1;
            return Ok(MeasOutcome::NotInitialised);
        }
        let (Some(t_front), Some(t_now)) = (
            self.nodes.front().map(|n| n.t),
            self.nodes.back().map(|n| n.t),
        ) else {
            return Ok(MeasOutcome::NotInitialised);
        };
        if m.t <= t_front + T_EPS {
            self.stats.sensor_mut(sensor).rejected_too_old += 1;
            return Ok(MeasOutcome::TooOld);
        }
        if self.meas.len() >= self.cfg.measurement_buffer_len {
            if let Some(old) = self.meas.pop_front() {
                if old.status == Status::Pending {
                    self.stats.sensor_mut(old.sensor()).dropped_buffer_full += 1;
                }
            }
        }
        let idx = self.meas.partition_point(|b| b.t <= m.t);
        self.meas.insert(idx, m);
        if m.t > t_now + T_EPS {
            return Ok(MeasOutcome::Pending);
        }
        if (m.t - t_now).abs() <= T_EPS && idx + 1 == self.meas.len() {
            // At the current instant and last in order: fuse in place.
            let mut b = self.meas[idx];
            self.fuse(&mut b)?;
            self.meas[idx] = b;
            if let Some(n) = self.nodes.back_mut() {
                n.x = *self.core.state();
                n.p = *self.core.covariance();
            }
        } else {
            // Late: restore the node before t_m and re-propagate.
            let k = self.nodes.partition_point(|n| n.t < m.t - T_EPS).max(1);
            self.replay_from(k)?;
        }
        let b = self.meas[idx];
        Ok(match b.status {
            Status::Accepted => MeasOutcome::Fused { nis: b.nis },
            Status::Rejected => MeasOutcome::Rejected { nis: b.nis },
            Status::Pending => MeasOutcome::Pending,
        })
    }

    /// Recompute nodes `k..` from node `k − 1`.
    fn replay_from(&mut self, k: usize) -> Result<(), EstimationError> {
        let Some(start) = self.nodes.get(k - 1).copied() else {
            return Ok(());
        };
        self.stats.replays += 1;
        self.core.set(start.x, start.p);
        for j in k..self.nodes.len() {
            let (t0, u0) = (self.nodes[j - 1].t, self.nodes[j - 1].imu);
            let (t1, u1) = (self.nodes[j].t, self.nodes[j].imu);
            self.run_interval(t0, &u0, t1, &u1)?;
            let n = &mut self.nodes[j];
            n.x = *self.core.state();
            n.p = *self.core.covariance();
            self.stats.replayed_intervals += 1;
        }
        Ok(())
    }

    /// Propagate the core from `t0` to `t1` (IMU `u0` at `t0`, `u1` at `t1`),
    /// fusing buffered measurements stamped in `(t0, t1]` in time order.
    pub(super) fn run_interval(
        &mut self,
        t0: f64,
        u0: &ImuInput,
        t1: f64,
        u1: &ImuInput,
    ) -> Result<(), EstimationError> {
        let mut t = t0;
        let mut i = self.meas.partition_point(|m| m.t <= t0 + T_EPS);
        while i < self.meas.len() && self.meas[i].t <= t1 + T_EPS {
            let tm = self.meas[i].t.clamp(t, t1);
            self.advance(t, tm, t0, u0, t1, u1)?;
            t = tm;
            let mut b = self.meas[i];
            self.fuse(&mut b)?;
            self.meas[i] = b;
            i += 1;
        }
        self.advance(t, t1, t0, u0, t1, u1)
    }

    /// Fuse one buffered measurement into the core at the current time.
    fn fuse(&mut self, b: &mut BufferedMeas) -> Result<(), EstimationError> {
        let first = b.status == Status::Pending;
        if b.status == Status::Rejected {
            return Ok(());
        }
        let sensor = b.sensor();
        let dim = match b.kind {
            MeasKind::Baro { .. } => 1,
            _ => 6,
        };
        let gate = if first {
            self.gates[dim - 1]
        } else {
            f64::INFINITY
        };
        let report = match b.kind {
            MeasKind::Mocap { p, q } => self.core.update_mocap(b.t, &p, &q, gate)?,
            MeasKind::Gps { p, v } => self.core.update_gps(b.t, &p, &v, gate)?,
            MeasKind::Baro { z } => self.core.update_baro(b.t, z, gate)?,
        };
        if first {
            b.nis = report.nis;
            let si = sensor_index(sensor);
            if report.accepted {
                b.status = Status::Accepted;
                self.stats.sensor_mut(sensor).fused += 1;
                if let Some(last) = self.last_fused_t[si] {
                    let gap = b.t - last;
                    if gap > self.cfg.dropout_gap_s {
                        self.last_recovery = Some(RecoveryReport {
                            sensor,
                            gap_s: gap,
                            update: report,
                        });
                    }
                }
                self.last_fused_t[si] = Some(self.last_fused_t[si].map_or(b.t, |l| l.max(b.t)));
            } else {
                b.status = Status::Rejected;
                self.stats.sensor_mut(sensor).rejected_gate += 1;
            }
            self.last_update = Some(report);
        }
        Ok(())
    }
}
