//! The formation centre estimate: leader–follower consensus.
//!
//! Every robot `i` keeps an estimate `ĉ_i` of the formation centre and `ĉ̇_i`
//! of its velocity, and publishes them *relative to itself* (`ĉ_i − p_i`),
//! so a receiver at `p` reconstructs `ĉ_j = p + (p_j − p) + (ĉ_j − p_j)`
//! from the relative vector to the neighbour and the neighbour's offset.
//!
//! * **Leaders** (one or more) hold absolute information: `ĉ = c_ref(t)`,
//!   `ĉ̇ = ċ_ref(t)` from the operator's formation or a trajectory.
//! * **Followers** run the second-order consensus with velocity feed-forward
//!   (Ren & Beard, *Distributed Consensus in Multi-vehicle Cooperative
//!   Control*, 2008, §4.2, the leader as a reference state):
//!   predict `ĉ_i += ĉ̇_i dt + ½ ĉ̈_i dt²`, `ĉ̇_i += ĉ̈_i dt`, then blend
//!   `x_i ← x_i + (1 − e^{−k dt}) (mean_j x_j(t) − x_i)` for `x = ĉ, ĉ̇, ĉ̈`
//!   (`k = k_c` for the position, `k_v` for the derivatives), where
//!   `ĉ_j(t) = ĉ_j + ĉ̇_j τ_j + ½ ĉ̈_j τ_j²` (and likewise `ĉ̇_j(t)`)
//!   extrapolates the neighbour's estimate over its message age `τ_j`. The
//!   update is a convex combination of the own prediction and the
//!   neighbours', so it is stable for any gain and delay; a formation moving
//!   with constant acceleration is a fixed point (no consensus lag), only
//!   jerk of the reference leaves a lag that shrinks with the gains.
//!
//! With a leader in every connected group the follower estimates converge to
//! the leader's (the leader is the root of a spanning tree of the sensing
//! graph and does not listen back). **Without a leader** the estimates still
//! agree with each other — the shape holds — but the agreed value is just
//! the average of the initial guesses, and noise and asymmetric
//! neighbourhoods let it random-walk: the formation drifts. An isolated
//! follower dead-reckons its estimate and lets the velocity decay.

use nalgebra::Vector3;

#[derive(Debug, Clone, Default, PartialEq)]
pub struct CenterEstimate {
    c: Option<Vector3<f64>>,
    v: Vector3<f64>,
    /// Centre acceleration, m/s² (feed-forward and extrapolation).
    a: Vector3<f64>,
}

impl CenterEstimate {
    /// `(ĉ, ĉ̇)`, or `None` before the first step.
    pub fn get(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        self.c.map(|c| (c, self.v))
    }

    /// The centre-acceleration estimate `ĉ̈`, m/s².
    pub fn acceleration(&self) -> Vector3<f64> {
        self.a
    }

    /// Leader: take the reference.
    pub fn set(&mut self, c: Vector3<f64>, v: Vector3<f64>, a: Vector3<f64>) {
        if c.iter()
            .chain(v.iter())
            .chain(a.iter())
            .all(|x| x.is_finite())
        {
            self.c = Some(c);
            self.v = v;
            self.a = a;
        }
    }

    /// Follower step. `neighbours` are `(ĉ_j, ĉ̇_j, ĉ̈_j)` already
    /// extrapolated to now; `own_p` seeds the estimate of a robot that never
    /// heard anyone.
    pub fn follow(
        &mut self,
        dt: f64,
        k_c: f64,
        k_v: f64,
        own_p: Vector3<f64>,
        neighbours: &[(Vector3<f64>, Vector3<f64>, Vector3<f64>)],
    ) {
        let m = neighbours.len();
        if m == 0 {
            let c = self.c.get_or_insert(own_p);
            *c += self.v * dt;
            self.v *= (-k_v * dt).exp();
            self.a = Vector3::zeros();
            return;
        }
        let (sc, sv, sa) = neighbours.iter().fold(
            (Vector3::zeros(), Vector3::zeros(), Vector3::zeros()),
            |(x, y, z), (c, v, a)| (x + c, y + v, z + a),
        );
        let k = m as f64;
        let (mc, mv, ma) = (sc / k, sv / k, sa / k);
        let Some(c) = self.c.as_mut() else {
            // first contact: adopt the neighbours' average outright
            self.c = Some(mc);
            self.v = mv;
            self.a = ma;
            return;
        };
        // exact exponential of the linear consensus keeps large dt·k stable
        let fc = 1.0 - (-k_c * dt).exp();
        let fv = 1.0 - (-k_v * dt).exp();
        // predict to now, then blend with the neighbours (also at now)
        *c += self.v * dt + 0.5 * self.a * dt * dt;
        self.v += self.a * dt;
        *c += fc * (mc - *c);
        self.v += fv * (mv - self.v);
        self.a += fv * (ma - self.a);
    }

    pub fn reset(&mut self) {
        self.c = None;
        self.v = Vector3::zeros();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A chain leader → f1 → f2 → f3 following a leader at constant
    /// velocity: after the transient every follower's estimate equals the
    /// leader's centre (the extrapolation removes the message-delay lag).
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn chain_of_followers_locks_onto_a_moving_leader() {
        let dt = 0.02;
        let vel = Vector3::new(1.0, 0.0, 0.0);
        let mut est = vec![CenterEstimate::default(); 4];
        est[1].set(
            Vector3::new(5.0, 5.0, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
        );
        for k in 0..500 {
            let t = k as f64 * dt;
            let published: Vec<_> = est.iter().map(|e| e.get()).collect();
            est[0].set(vel * t, vel, Vector3::zeros());
            for i in 1..4 {
                let nb: Vec<_> = [i - 1, i + 1]
                    .into_iter()
                    .filter(|&j| j < 4)
                    .filter_map(|j| published[j].map(|(c, v)| (c + v * dt, v, Vector3::zeros())))
                    .collect();
                est[i].follow(dt, 20.0, 10.0, Vector3::zeros(), &nb);
            }
        }
        let t = 499.0 * dt;
        for e in &est[1..] {
            let (c, v) = e.get().unwrap();
            assert!((c - vel * t).norm() < 1e-3, "{c:?}");
            assert!((v - vel).norm() < 1e-4);
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn leaderless_followers_agree_on_the_average() {
        let dt = 0.02;
        let mut est: Vec<CenterEstimate> = (0..3)
            .map(|i| {
                let mut e = CenterEstimate::default();
                e.set(
                    Vector3::new(i as f64, 0.0, 0.0),
                    Vector3::zeros(),
                    Vector3::zeros(),
                );
                e
            })
            .collect();
        for _ in 0..1000 {
            let p: Vec<_> = est.iter().map(|e| e.get().unwrap()).collect();
            for i in 0..3 {
                let nb: Vec<_> = (0..3)
                    .filter(|&j| j != i)
                    .map(|j| (p[j].0, p[j].1, Vector3::zeros()))
                    .collect();
                est[i].follow(dt, 4.0, 4.0, Vector3::zeros(), &nb);
            }
        }
        for e in &est {
            assert!((e.get().unwrap().0 - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-6);
        }
    }
}
