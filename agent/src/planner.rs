//! The planner worker: runs the onboard software's [`PlanJob`]s on a thread
//! of its own, beside the control loop, so that a long plan (a refined
//! minimum-snap of many waypoints) never holds up a control tick.
//!
//! The onboard software asks for a plan at simulated time `t` with a start
//! time `due_s = t + latency` ([`swarm_core::scenario::PlanningConfig`]);
//! the node submits it here at once and keeps ticking on the current
//! reference. At the first tick at or after `due_s` the node collects the
//! result with [`Planner::collect`]:
//!
//! * done in time: it takes effect at that tick (in lockstep the tick is
//!   fixed by `due_s`, so the run is reproducible whatever the planner's
//!   wall time was);
//! * not done: with a lockstep clock the node waits for it in wall time, up
//!   to `max_wait` (the simulated clock does not move meanwhile); with a
//!   wall clock `max_wait` is zero and the node never waits. A plan still
//!   not done is refused as [`Collected::Missed`] and its late result is
//!   dropped.
//!
//! A job superseded by a newer one before the worker started it is skipped
//! (only the newest plan can take effect).

use crate::mission::{Built, NotBuilt, PlanJob};
use crate::vehicle_onboard::VehicleSoftware;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_core::vehicle::MultirotorParams;

/// A plan the onboard software asked for.
#[derive(Debug, Clone)]
pub struct PlanTicket {
    /// Increasing per agent.
    pub id: u64,
    /// The plan; it starts, and must be ready, at its `t0_s()`.
    pub job: PlanJob,
    /// The vehicle model the plan is made for (the agent's own).
    pub params: MultirotorParams,
}

/// A finished plan.
#[derive(Debug, Clone)]
pub struct Finished {
    pub result: Result<Built, NotBuilt>,
    /// Wall time the worker spent on it, µs.
    pub compute_us: f64,
}

/// What [`Planner::collect`] found at the due tick.
#[derive(Debug, Clone)]
pub enum Collected {
    /// The plan (or why it could not be made), and how long the tick
    /// waited for it, µs (0 when it was done in time).
    Done(Box<Finished>, f64),
    /// Not done within the wait: refused; waited this long, µs.
    Missed(f64),
}

/// Counters over the run, logged at exit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PlannerStats {
    pub submitted: u64,
    pub collected: u64,
    pub missed: u64,
    /// Jobs the worker skipped or whose result nobody collected (superseded).
    pub superseded: u64,
    /// Longest planning wall time, µs.
    pub compute_max_us: f64,
    /// Longest wall time a tick waited for a plan, µs.
    pub wait_max_us: f64,
}

struct Job {
    ticket: PlanTicket,
}

struct Done {
    id: u64,
    finished: Option<Finished>,
}

/// The worker thread and its channels.
pub struct Planner {
    jobs: Sender<Job>,
    done: Receiver<Done>,
    /// Results received but not collected yet, by ticket.
    ready: BTreeMap<u64, Finished>,
    /// The newest ticket submitted (older ones are superseded).
    newest: Arc<AtomicU64>,
    stats: PlannerStats,
}

impl Planner {
    /// Start the worker thread.
    pub fn spawn() -> std::io::Result<Self> {
        let (jobs, job_rx) = mpsc::channel::<Job>();
        let (done_tx, done) = mpsc::channel::<Done>();
        let newest = Arc::new(AtomicU64::new(0));
        let seen = newest.clone();
        std::thread::Builder::new()
            .name("planner".into())
            .spawn(move || {
                while let Ok(Job { ticket }) = job_rx.recv() {
                    let finished = (ticket.id >= seen.load(Ordering::Acquire)).then(|| {
                        let t0 = Instant::now();
                        let result = ticket.job.run(&ticket.params);
                        Finished {
                            result,
                            compute_us: t0.elapsed().as_secs_f64() * 1e6,
                        }
                    });
                    if done_tx
                        .send(Done {
                            id: ticket.id,
                            finished,
                        })
                        .is_err()
                    {
                        break; // the node has gone
                    }
                }
            })?;
        Ok(Self {
            jobs,
            done,
            ready: BTreeMap::new(),
            newest,
            stats: PlannerStats::default(),
        })
    }

    /// Hand a plan to the worker (returns at once).
    pub fn submit(&mut self, ticket: PlanTicket) {
        self.newest.fetch_max(ticket.id, Ordering::AcqRel);
        self.stats.submitted += 1;
        if self.jobs.send(Job { ticket }).is_err() {
            // the worker died (a panic in a planner): the plan is missed
            // at its due tick, like one that is too slow
            tracing::error!("planner worker is gone");
        }
    }

    /// The result of ticket `id`, due now: what has arrived, else waited
    /// for up to `max_wait` of wall time.
    pub fn collect(&mut self, id: u64, max_wait: Duration) -> Collected {
        let start = Instant::now();
        let deadline = start + max_wait;
        let found = loop {
            self.drain_ready();
            if let Some(f) = self.ready.remove(&id) {
                break Some(f);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break None;
            }
            match self.done.recv_timeout(left) {
                Ok(d) => self.store(d),
                Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => {
                    self.drain_ready();
                    break self.ready.remove(&id);
                }
            }
        };
        // anything older can no longer take effect
        let stale: Vec<u64> = self.ready.range(..id).map(|(k, _)| *k).collect();
        for k in stale {
            self.ready.remove(&k);
            self.stats.superseded += 1;
        }
        let waited_us = start.elapsed().as_secs_f64() * 1e6;
        self.stats.wait_max_us = self.stats.wait_max_us.max(waited_us);
        match found {
            Some(f) => {
                self.stats.collected += 1;
                self.stats.compute_max_us = self.stats.compute_max_us.max(f.compute_us);
                Collected::Done(Box::new(f), waited_us)
            }
            None => {
                self.stats.missed += 1;
                Collected::Missed(waited_us)
            }
        }
    }

    pub fn stats(&self) -> PlannerStats {
        self.stats
    }

    fn drain_ready(&mut self) {
        while let Ok(d) = self.done.try_recv() {
            self.store(d);
        }
    }

    fn store(&mut self, d: Done) {
        match d.finished {
            Some(f) => {
                self.ready.insert(d.id, f);
            }
            None => self.stats.superseded += 1,
        }
    }
}

/// The planner as the onboard software sees it around each step: the due
/// plan collected and delivered before the step, the plans asked for in
/// the step submitted after it. The worker starts with the first plan.
pub struct PlannerPort {
    planner: Option<Planner>,
    /// Longest wall time a tick waits for a due plan.
    wait: Duration,
}

impl PlannerPort {
    /// `wait`: `[planning] lockstep_wait_max_s` in lockstep, zero on a
    /// wall clock.
    pub fn new(wait: Duration) -> Self {
        Self {
            planner: None,
            wait,
        }
    }

    /// Before the step of the tick at `t`: deliver the plan due now.
    pub fn before_step(&mut self, sw: &mut dyn VehicleSoftware, t: f64) {
        let Some(ticket) = sw.plan_due(t) else {
            return;
        };
        let outcome = match self.planner.as_mut() {
            Some(p) => p.collect(ticket, self.wait),
            None => Collected::Missed(0.0),
        };
        sw.deliver_plan(ticket, outcome, t);
    }

    /// After the step: hand the plans it asked for to the worker.
    pub fn after_step(&mut self, sw: &mut dyn VehicleSoftware) {
        for ticket in sw.take_plan_requests() {
            if self.planner.is_none() {
                match Planner::spawn() {
                    Ok(p) => self.planner = Some(p),
                    Err(e) => {
                        // the plan is missed at its due tick
                        tracing::error!(error = %e, "cannot start the planner thread");
                        continue;
                    }
                }
            }
            if let Some(p) = self.planner.as_mut() {
                p.submit(ticket);
            }
        }
    }

    /// The worker's counters, once it started.
    pub fn stats(&self) -> Option<PlannerStats> {
        self.planner.as_ref().map(Planner::stats)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use swarm_core::vehicle::VehicleSpec;
    use swarm_multirotor::planning::fly::FlyOptions;
    use swarm_proto::operator::CommandWaypoint;
    use swarm_proto::trajectory::FlatOutputs;

    fn crazyflie() -> MultirotorParams {
        VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
    }

    fn ticket(id: u64, n: usize, refine: bool) -> PlanTicket {
        let waypoints = (1..=n)
            .map(|k| {
                let a = 0.6 * k as f64;
                CommandWaypoint {
                    p_m: [1.5 * a.cos(), 1.5 * a.sin(), 1.0 + 0.05 * k as f64],
                    yaw_rad: None,
                }
            })
            .collect();
        PlanTicket {
            id,
            job: PlanJob::Waypoints {
                start: FlatOutputs::hold(Vector3::new(1.5, 0.0, 1.0), 0.0),
                t0_s: 1.0,
                waypoints,
                opts: FlyOptions {
                    v_max_m_s: 1.0,
                    a_max_m_s2: 2.0,
                    max_thrust_fraction: None,
                    refine_times: refine,
                },
            },
            params: crazyflie(),
        }
    }

    #[test]
    fn a_plan_collected_with_time_to_wait_is_the_plan_the_job_makes() {
        let mut p = Planner::spawn().unwrap();
        let t = ticket(1, 4, false);
        let direct = t.job.run(&t.params).unwrap();
        p.submit(t);
        let Collected::Done(f, _) = p.collect(1, Duration::from_secs(30)) else {
            panic!("missed with 30 s to wait");
        };
        assert_eq!(f.result.unwrap(), direct);
        assert!(f.compute_us > 0.0);
        let s = p.stats();
        assert_eq!((s.submitted, s.collected, s.missed), (1, 1, 0));
    }

    #[test]
    fn without_a_wait_an_unfinished_plan_is_missed_and_the_next_one_still_lands() {
        let mut p = Planner::spawn().unwrap();
        // a long job first (refined times through 12 waypoints), collected
        // at once: it cannot be done in zero wall time
        p.submit(ticket(1, 12, true));
        assert!(matches!(p.collect(1, Duration::ZERO), Collected::Missed(_)));
        // the next plan is collected once done; the late result of the
        // first one is dropped, never delivered
        p.submit(ticket(2, 3, false));
        let Collected::Done(f, _) = p.collect(2, Duration::from_secs(60)) else {
            panic!("the second plan was missed with 60 s to wait");
        };
        assert!(f.result.is_ok());
        assert!(p.ready.is_empty(), "nothing older is kept");
        let s = p.stats();
        assert_eq!((s.submitted, s.collected, s.missed), (2, 1, 1));
    }

    #[test]
    fn a_superseded_job_is_skipped_and_never_delivered() {
        let mut p = Planner::spawn().unwrap();
        // three jobs at once: the worker may start the first before the
        // others arrive, but tickets older than the newest never come back
        for id in 1..=3 {
            p.submit(ticket(id, 3, false));
        }
        let Collected::Done(_, _) = p.collect(3, Duration::from_secs(30)) else {
            panic!("missed");
        };
        // the worker answers in order, so both older answers (skipped, or
        // made and then dropped) came before the newest one
        assert!(p.ready.is_empty());
        assert_eq!(p.stats().superseded, 2);
    }
}
