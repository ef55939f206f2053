//! One row of `telemetry.csv`: the truth and what the agent reported at
//! one tick.

use std::fmt;

/// The header line of `telemetry.csv`.
pub const TELEMETRY_HEADER: &str =
    "t,id,mode,x,y,z,ex,ey,ez,rx,ry,rz,vx,vy,vz,roll,pitch,yaw,sx,sy,sz";

/// One `telemetry.csv` row ([`TELEMETRY_HEADER`]): the true state at the
/// tick, the agent's estimate, reference and 1-σ of its estimate. Its
/// [`Display`](fmt::Display) is the CSV line: time to 0.1 ms, positions to
/// 1 µm, velocities and angles to 5 decimals, absent values empty.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryRow {
    /// Simulation time, s.
    pub t: f64,
    pub id: u32,
    /// The agent's mode, `missed` when it did not answer the tick.
    pub mode: String,
    /// True position, m.
    pub p: [f64; 3],
    /// The agent's position estimate, m.
    pub estimate: Option<[f64; 3]>,
    /// The agent's reference position, m (multirotors only).
    pub reference: Option<[f64; 3]>,
    /// True velocity, m/s.
    pub v: [f64; 3],
    /// True roll, pitch, yaw, rad.
    pub rpy: [f64; 3],
    /// 1-σ of the estimate, `√max(var, 0)` per axis, m.
    pub sigma: Option<[f64; 3]>,
}

impl fmt::Display for TelemetryRow {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let opt =
            |v: Option<[f64; 3]>, k: usize| v.map(|v| format!("{:.6}", v[k])).unwrap_or_default();
        let (p, v, a) = (self.p, self.v, self.rpy);
        let (e, r, s) = (self.estimate, self.reference, self.sigma);
        write!(
            f,
            "{:.4},{},{},{:.6},{:.6},{:.6},{},{},{},{},{},{},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{}",
            self.t, self.id, self.mode, p[0], p[1], p[2],
            opt(e, 0), opt(e, 1), opt(e, 2),
            opt(r, 0), opt(r, 1), opt(r, 2),
            v[0], v[1], v[2], a[0], a[1], a[2],
            opt(s, 0), opt(s, 1), opt(s, 2)
        )
    }
}
