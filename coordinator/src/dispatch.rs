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
//!
//! **No colliding lines.** Before anything is sent, the plan's exact
//! minimum separation along the synchronised lines is computed here (not
//! taken from the reply) with the pair that attains it; below `2R` the
//! dispatch is refused as a whole ([`Refused`], naming that pair, their
//! goals, the separation and `2R`) and no agent gets a line, so the robots
//! keep what they were doing (hovering). This covers goals closer than
//! `2R` as well as goals far enough apart whose straight lines meet.

use crate::capt::closest_pair;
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
    /// Whether the lines were sent (`false`: refused, see `refusal`).
    pub sent: bool,
    /// Why the plan was not sent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refusal: Option<Refusal>,
}

/// Why a plan was refused: two robots would come closer than `2R`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Refusal {
    /// The two agents that would come closest.
    pub ids: [AgentId; 2],
    /// Their starts and assigned goals, m.
    pub starts: [[f64; 3]; 2],
    pub goals: [[f64; 3]; 2],
    /// Their smallest centre distance along the lines, m.
    pub separation_m: f64,
    /// `2R`, m.
    pub required_m: f64,
    /// Where along the lines it occurs: 0 at the starts, 1 at the goals.
    pub beta: f64,
    /// `goals_too_close`, `starts_too_close` or `lines_meet`.
    pub kind: &'static str,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [a, b] = self.ids;
        let p = |x: &[f64; 3]| format!("({:.3}, {:.3}, {:.3})", x[0], x[1], x[2]);
        let dist =
            |x: &[f64; 3], y: &[f64; 3]| (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>().sqrt();
        let why = match self.kind {
            "goals_too_close" => format!(
                "their goals are {:.3} m apart",
                dist(&self.goals[0], &self.goals[1])
            ),
            "starts_too_close" => format!(
                "they start {:.3} m apart",
                dist(&self.starts[0], &self.starts[1])
            ),
            _ => format!(
                "their straight lines meet {:.0} % of the way",
                100.0 * self.beta
            ),
        };
        write!(
            f,
            "CAPT dispatch refused: robots {a} and {b} would come {:.3} m apart, below 2R = {:.3} m \
             ({why}; robot {a} {} -> goal {}, robot {b} {} -> goal {}); no trajectory was sent",
            self.separation_m,
            self.required_m,
            p(&self.starts[0]),
            p(&self.goals[0]),
            p(&self.starts[1]),
            p(&self.goals[1]),
        )
    }
}

/// The error of a refused dispatch; it carries the plan that was not sent
/// (with its [`Refusal`]), so callers can record it.
#[derive(Debug, Clone)]
pub struct Refused(pub Box<Dispatched>);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.0.refusal {
            Some(r) => r.fmt(f),
            None => write!(f, "CAPT dispatch refused"),
        }
    }
}

impl std::error::Error for Refused {}

/// Check a plan (agent `ids`, their `starts` and assigned `goals`, in the
/// same order) against `2R`: the closest pair along the synchronised
/// straight lines must stay at least `2·radius_m` apart.
#[allow(clippy::result_large_err)] // rare, and it carries the whole pair to the operator
pub fn check_separation(
    ids: &[AgentId],
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    radius_m: f64,
) -> Result<(), Refusal> {
    let required_m = 2.0 * radius_m;
    let Some(c) = closest_pair(starts, goals) else {
        return Ok(());
    };
    // NaN compares false: a non-finite separation is refused too
    if c.distance_m >= required_m {
        return Ok(());
    }
    let gap =
        |x: &[f64; 3], y: &[f64; 3]| (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>().sqrt();
    let kind = if gap(&goals[c.i], &goals[c.j]) < required_m {
        "goals_too_close"
    } else if gap(&starts[c.i], &starts[c.j]) < required_m {
        "starts_too_close"
    } else {
        "lines_meet"
    };
    Err(Refusal {
        ids: [ids[c.i], ids[c.j]],
        starts: [starts[c.i], starts[c.j]],
        goals: [goals[c.i], goals[c.j]],
        separation_m: c.distance_m,
        required_m,
        beta: c.beta,
        kind,
    })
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
    let refusal = check_separation(&ids, &starts, &goals, req.radius_m).err();
    let plan = Dispatched {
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
        sent: refusal.is_none(),
        refusal,
    };
    if let Some(r) = &plan.refusal {
        tracing::warn!(reason = %r, "CAPT lines not sent");
        return Err(Refused(Box::new(plan)).into());
    }
    let (starts, goals) = (&plan.starts, &plan.goals);
    for (k, (id, st)) in flying.iter().enumerate() {
        let yaw = so3::quat_from_wxyz(st.q_wxyz)
            .map(|q| so3::yaw_of(&q))
            .unwrap_or(0.0);
        let traj = Trajectory::line(
            t0_s,
            Vector3::from(starts[k]),
            Vector3::from(goals[k]),
            yaw,
            plan.duration_s,
        );
        let cmd = AgentCommand {
            schema: SCHEMA_VERSION,
            at_t: Some(t0_s),
            command: CommandKind::FollowTrajectory { trajectory: traj },
        };
        swarm_net::put_command(session, &keys.agent_command(*id), encode(&cmd)?)
            .await
            .with_context(|| format!("sending agent {id} its trajectory"))?;
    }
    Ok(plan)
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

    /// Goals 5 cm apart (closer than the robots' size): refused, naming
    /// the two robots, their goals, the separation and 2R.
    #[test]
    fn goals_closer_than_2r_are_refused_naming_the_closest_pair() {
        let ids = [4, 7, 9];
        let starts = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]];
        let goals = [[0.0, 2.0, 1.0], [0.05, 2.0, 1.0], [2.0, 2.0, 1.0]];
        let r = check_separation(&ids, &starts, &goals, 0.15).unwrap_err();
        assert_eq!(r.ids, [4, 7]);
        assert_eq!(r.goals, [goals[0], goals[1]]);
        assert_eq!(r.kind, "goals_too_close");
        assert!((r.separation_m - 0.05).abs() < 1e-12, "{r:?}");
        assert!((r.required_m - 0.30).abs() < 1e-15);
        let msg = r.to_string();
        for needle in [
            "robots 4 and 7",
            "0.050 m apart",
            "2R = 0.300 m",
            "(0.050, 2.000, 1.000)",
        ] {
            assert!(msg.contains(needle), "'{msg}' should say '{needle}'");
        }
        // the same goals 0.30 m apart are accepted (2R exactly)
        let goals = [[0.0, 2.0, 1.0], [0.30, 2.0, 1.0], [2.0, 2.0, 1.0]];
        assert_eq!(check_separation(&ids, &starts, &goals, 0.15), Ok(()));
        // one robot has no pair
        assert_eq!(
            check_separation(&[1], &starts[..1], &goals[..1], 0.15),
            Ok(())
        );
    }

    /// Goals and starts far apart but crossing lines: refused as meeting
    /// half way; robots already too close are named as such.
    #[test]
    fn crossing_lines_and_close_starts_are_refused() {
        // head-on along x, 0.1 m apart in height
        let starts = [[0.0, 0.0, 1.0], [2.0, 0.0, 1.1]];
        let goals = [[2.0, 0.0, 1.0], [0.0, 0.0, 1.1]];
        let r = check_separation(&[0, 1], &starts, &goals, 0.15).unwrap_err();
        assert_eq!(r.kind, "lines_meet");
        // they pass each other half way, 0.1 m apart
        assert!(
            (r.beta - 0.5).abs() < 1e-12 && (r.separation_m - 0.1).abs() < 1e-12,
            "{r:?}"
        );
        assert!(r.to_string().contains("meet 50 % of the way"), "{r}");
        let starts = [[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]];
        let goals = [[0.0, 2.0, 1.0], [1.0, 2.0, 1.0]];
        let r = check_separation(&[0, 1], &starts, &goals, 0.15).unwrap_err();
        assert_eq!(r.kind, "starts_too_close");
        assert!(
            (r.separation_m - 0.2).abs() < 1e-12 && r.beta == 0.0,
            "{r:?}"
        );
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
