//! CAPT dispatch: take the live agents' positions from their state keys,
//! ask the coordinator's `capt` queryable (CONTRACT.md) for the assignment,
//! and send every agent its synchronised straight line as a
//! `follow_trajectory` command that starts at a common simulation time.
//!
//! Used by `swarm capt --goals FILE` against a running swarm, by the
//! launcher for a scenario's `capt` mission step, and by the coordinator's
//! own incident responder ([`crate::incident`]). Agents that join or leave
//! between the query and the dispatch are handled by re-planning with the
//! new set (up to [`MAX_PLANS`] times), so every live agent gets a plan
//! from the same solve, or none does.

use anyhow::{anyhow, bail, Context, Result};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarm_core::formation_shapes::Formation;
use swarm_core::so3;
use swarm_proto::agent_state::AgentState;
use swarm_proto::coordinator::{CaptReply, CaptRequest, ErrorReply};
use swarm_proto::keys::{AgentId, Keys};
use swarm_proto::operator::{AgentCommand, CommandKind};
use swarm_proto::trajectory::Trajectory;
use swarm_proto::{encode, SCHEMA_VERSION};
use zenoh::Session;

/// Plans attempted when the set of live agents keeps changing.
pub const MAX_PLANS: usize = 3;

/// Where the agents go.
#[derive(Debug, Clone)]
pub enum Goals {
    /// These positions, m (at least as many as flying agents).
    Fixed(Vec<[f64; 3]>),
    /// The slots of a formation for the number of flying agents (the
    /// incident responder's stand-off positions).
    Slots(Formation),
}

impl Goals {
    fn for_count(&self, n: usize) -> Vec<[f64; 3]> {
        match self {
            Goals::Fixed(g) => g.clone(),
            Goals::Slots(f) => f.slots(n).into_iter().map(Into::into).collect(),
        }
    }
}

/// What to dispatch.
#[derive(Debug, Clone)]
pub struct DispatchRequest {
    pub goals: Goals,
    /// Robot radius for the CAPT guarantee, m.
    pub radius_m: f64,
    pub v_max_m_s: Option<f64>,
    /// Simulation time between the newest agent state and the common start, s.
    pub lead_s: f64,
    /// Wall time allowed for the coordinator's reply.
    pub query_timeout: Duration,
    /// Wall time allowed to hear every live agent's state.
    pub state_timeout: Duration,
}

/// A dispatched plan (also written as `capt-dispatch.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Dispatched {
    /// Common start time of the trajectories, s of simulation time.
    pub t0_s: f64,
    pub duration_s: f64,
    pub radius_m: f64,
    pub cost_m2: f64,
    pub min_separation_m: f64,
    pub safe: bool,
    pub certified: bool,
    /// Agent ids, in the order of `starts`.
    pub ids: Vec<AgentId>,
    pub starts: Vec<[f64; 3]>,
    /// Goal assigned to each agent (same order as `ids`).
    pub goals: Vec<[f64; 3]>,
    /// Goal index (into the request's goal list) of each agent.
    pub assignment: Vec<usize>,
    /// Times the set of live agents changed and the plan was redone.
    pub replans: usize,
    /// Wall time of the coordinator query (round trip), s.
    pub query_wall_s: f64,
    /// Solver time reported by the coordinator, s.
    pub solve_s: f64,
}

/// Ids of the live agents (liveliness tokens).
async fn live_agents(session: &Session, keys: &Keys) -> Result<BTreeSet<AgentId>> {
    let replies = session
        .liveliness()
        .get(keys.agent_alive_all())
        .timeout(Duration::from_secs(2))
        .await
        .map_err(|e| anyhow!("asking for live agents: {e}"))?;
    let mut ids = BTreeSet::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            if let Some(id) = keys.agent_id_of(s.key_expr().as_str()) {
                ids.insert(id);
            }
        }
    }
    Ok(ids)
}

/// Latest state of every agent, kept fresh by a subscriber.
pub struct StateCache {
    states: Arc<Mutex<BTreeMap<AgentId, AgentState>>>,
    /// States refused (undecodable, absurd, wrong id, older than the cached one).
    stats: Arc<Mutex<swarm_proto::DecodeStats>>,
    _sub: zenoh::pubsub::Subscriber<()>,
}

impl StateCache {
    pub async fn new(session: &Session, keys: &Keys) -> Result<Self> {
        let states: Arc<Mutex<BTreeMap<AgentId, AgentState>>> =
            Arc::new(Mutex::new(BTreeMap::new()));
        let stats = Arc::new(Mutex::new(swarm_proto::DecodeStats::default()));
        let (s2, st2, k2) = (states.clone(), stats.clone(), keys.clone());
        let _sub = session
            .declare_subscriber(keys.agent_state_all())
            .callback(move |s| {
                let key = s.key_expr().as_str();
                let Ok(mut rej) = st2.lock() else { return };
                if s.payload().len() > swarm_proto::plausible::MAX_STATE_BYTES {
                    let n = s.payload().len();
                    rej.reject(
                        key,
                        swarm_proto::RejectClass::TooLarge,
                        &format!("state of {n} bytes"),
                    );
                    return;
                }
                let Some(st) = rej.decode::<AgentState>(key, &s.payload().to_bytes()) else {
                    return;
                };
                if let Err(r) = swarm_proto::plausible::agent_state(&st, k2.agent_id_of(key)) {
                    rej.reject(key, r.class, &r.reason);
                    return;
                }
                let Ok(mut g) = s2.lock() else { return };
                if let Some(old) = g.get(&st.id).filter(|o| o.t > st.t) {
                    let reason = format!("state at t = {} s after one at {} s", st.t, old.t);
                    rej.reject(key, swarm_proto::RejectClass::Stale, &reason);
                    return;
                }
                g.insert(st.id, st);
            })
            .await
            .map_err(|e| anyhow!("subscribing to agent states: {e}"))?;
        Ok(Self {
            states,
            stats,
            _sub,
        })
    }

    /// The refusal counters of the state subscriber so far.
    pub fn rejections(&self) -> swarm_proto::DecodeStats {
        let mut out = swarm_proto::DecodeStats::default();
        if let Ok(g) = self.stats.lock() {
            out.merge(&g);
        }
        out
    }

    fn snapshot(&self) -> BTreeMap<AgentId, AgentState> {
        self.states.lock().map(|g| g.clone()).unwrap_or_default()
    }

    /// States of all of `ids`, waiting up to `timeout` for the missing ones.
    async fn states_of(
        &self,
        ids: &BTreeSet<AgentId>,
        timeout: Duration,
    ) -> Result<BTreeMap<AgentId, AgentState>> {
        let until = Instant::now() + timeout;
        loop {
            let snap = self.snapshot();
            let missing: Vec<AgentId> = ids
                .iter()
                .filter(|i| !snap.contains_key(i))
                .copied()
                .collect();
            if missing.is_empty() {
                return Ok(snap.into_iter().filter(|(i, _)| ids.contains(i)).collect());
            }
            if Instant::now() > until {
                bail!("no state heard from live agents {missing:?} within {timeout:?}");
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// One CAPT query; the coordinator's `{error}` reply becomes an error.
pub async fn query(
    session: &Session,
    keys: &Keys,
    req: &CaptRequest,
    timeout: Duration,
) -> Result<CaptReply> {
    let bytes = encode(req)?;
    let replies = session
        .get(keys.coordinator_capt())
        .payload(bytes)
        .timeout(timeout)
        .await
        .map_err(|e| anyhow!("querying {}: {e}", keys.coordinator_capt()))?;
    match replies.recv_async().await {
        Ok(r) => match r.result() {
            Ok(s) => swarm_proto::codec::decode_unversioned::<CaptReply>(&s.payload().to_bytes())
                .context("decoding the coordinator's reply"),
            Err(e) => {
                let why =
                    swarm_proto::codec::decode_unversioned::<ErrorReply>(&e.payload().to_bytes())
                        .map(|r| r.error)
                        .unwrap_or_else(|_| "unreadable error reply".into());
                bail!("the coordinator refused the request: {why}")
            }
        },
        Err(_) => bail!(
            "no reply from {} within {timeout:?} (is the coordinator running?)",
            keys.coordinator_capt()
        ),
    }
}

/// Run `plan` on the set of live agents until the set is the same before
/// and after planning (at most [`MAX_PLANS`] times): a robot that joins or
/// leaves while the coordinator solves makes the plan stale, so it is redone
/// with the new set. Returns the plan, the set it was made for and the
/// number of re-plans.
pub async fn plan_for_stable_set<T, L, LF, P, PF>(
    mut live: L,
    mut plan: P,
) -> Result<(T, BTreeSet<AgentId>, usize)>
where
    L: FnMut() -> LF,
    LF: std::future::Future<Output = Result<BTreeSet<AgentId>>>,
    P: FnMut(BTreeSet<AgentId>) -> PF,
    PF: std::future::Future<Output = Result<T>>,
{
    let mut replans = 0;
    loop {
        let before = live().await?;
        let planned = plan(before.clone()).await?;
        let after = live().await?;
        if after == before {
            return Ok((planned, before, replans));
        }
        replans += 1;
        if replans >= MAX_PLANS {
            bail!("the set of live agents changed during each of {MAX_PLANS} plans");
        }
        tracing::info!(
            before = before.len(),
            after = after.len(),
            "agents joined or left: re-planning"
        );
    }
}

/// A plan made for one set of live agents.
struct Planned {
    flying: Vec<(AgentId, AgentState)>,
    goals: Vec<[f64; 3]>,
    reply: CaptReply,
    query_wall_s: f64,
}

/// Plan with the live agents in `hover` or `track` and send each its trajectory.
pub async fn dispatch(
    session: &Session,
    keys: &Keys,
    cache: &StateCache,
    req: &DispatchRequest,
) -> Result<Dispatched> {
    let plan = |live: BTreeSet<AgentId>| async move {
        let states = cache.states_of(&live, req.state_timeout).await?;
        let flying: Vec<(AgentId, AgentState)> = states
            .iter()
            .filter(|(_, s)| s.kind == "multirotor" && matches!(s.mode.as_str(), "hover" | "track"))
            .map(|(i, s)| (*i, s.clone()))
            .collect();
        if flying.is_empty() {
            bail!(
                "no multirotor agent in hover or track to dispatch ({} live: {})",
                live.len(),
                states
                    .iter()
                    .map(|(i, s)| format!("{i} {}", s.mode))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let goals = req.goals.for_count(flying.len());
        let creq = CaptRequest {
            starts: flying.iter().map(|(_, s)| s.p.to_vec()).collect(),
            goals: goals.iter().map(|p| p.to_vec()).collect(),
            radius: req.radius_m,
            v_max: req.v_max_m_s,
        };
        let t_q = Instant::now();
        let reply = query(session, keys, &creq, req.query_timeout).await?;
        let query_wall_s = t_q.elapsed().as_secs_f64();
        if reply.assignment.len() != flying.len()
            || reply.assignment.iter().any(|&j| j >= goals.len())
        {
            bail!("the coordinator's assignment does not match the request");
        }
        Ok(Planned {
            flying,
            goals,
            reply,
            query_wall_s,
        })
    };
    let (planned, _, replans) = plan_for_stable_set(|| live_agents(session, keys), plan).await?;
    let Planned {
        flying,
        goals: all_goals,
        reply,
        query_wall_s,
    } = planned;
    let t_newest = flying
        .iter()
        .map(|(_, s)| s.t)
        .fold(f64::NEG_INFINITY, f64::max);
    let t0_s = t_newest + req.lead_s;
    let ids: Vec<AgentId> = flying.iter().map(|(i, _)| *i).collect();
    let starts: Vec<[f64; 3]> = flying.iter().map(|(_, s)| s.p).collect();
    let goals: Vec<[f64; 3]> = reply.assignment.iter().map(|&j| all_goals[j]).collect();
    for (k, (id, st)) in flying.iter().enumerate() {
        let yaw = so3::quat_from_wxyz(st.q_wxyz)
            .map(|q| so3::yaw_of(&q))
            .unwrap_or(0.0);
        let traj = Trajectory::line(
            t0_s,
            Vector3::from(starts[k]),
            Vector3::from(goals[k]),
            yaw,
            reply.duration_s,
        );
        let cmd = AgentCommand {
            schema: SCHEMA_VERSION,
            at_t: Some(t0_s),
            command: CommandKind::FollowTrajectory { trajectory: traj },
        };
        session
            .put(keys.agent_command(*id), encode(&cmd)?)
            .await
            .map_err(|e| anyhow!("sending agent {id} its trajectory: {e}"))?;
    }
    Ok(Dispatched {
        t0_s,
        duration_s: reply.duration_s,
        radius_m: req.radius_m,
        cost_m2: reply.cost,
        min_separation_m: reply.min_separation_m,
        safe: reply.safe,
        certified: reply.certified,
        ids,
        starts,
        goals,
        assignment: reply.assignment,
        replans,
        query_wall_s,
        solve_s: reply.solve_time_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    fn set(ids: &[AgentId]) -> BTreeSet<AgentId> {
        ids.iter().copied().collect()
    }

    /// A robot leaves while the first plan is being made: the plan is
    /// redone for the robots that are left, and that plan is the one used.
    #[test]
    fn a_robot_leaving_during_planning_forces_a_replan() {
        // liveliness answers: before plan 1, after plan 1 (agent 2 gone),
        // before plan 2, after plan 2
        let answers = RefCell::new(vec![
            set(&[0, 1, 2]),
            set(&[0, 1]),
            set(&[0, 1]),
            set(&[0, 1]),
        ]);
        let plans = RefCell::new(Vec::new());
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let (planned, for_set, replans) = rt
            .block_on(plan_for_stable_set(
                || {
                    let next = answers.borrow_mut().remove(0);
                    async move { Ok(next) }
                },
                |live: BTreeSet<AgentId>| {
                    plans.borrow_mut().push(live.clone());
                    async move { Ok(live.len()) }
                },
            ))
            .unwrap();
        assert_eq!(replans, 1);
        assert_eq!(for_set, set(&[0, 1]));
        assert_eq!(planned, 2, "the plan used is the one for two robots");
        assert_eq!(*plans.borrow(), vec![set(&[0, 1, 2]), set(&[0, 1])]);
    }

    /// A swarm that never settles gives up with a clear error.
    #[test]
    fn a_set_that_keeps_changing_is_an_error() {
        let n = RefCell::new(0u32);
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let r = rt.block_on(plan_for_stable_set(
            || {
                *n.borrow_mut() += 1;
                let k = *n.borrow();
                async move { Ok(set(&[k])) }
            },
            |_live| async { Ok(()) },
        ));
        let e = format!("{:#}", r.unwrap_err());
        assert!(e.contains("changed during each"), "{e}");
    }
}
