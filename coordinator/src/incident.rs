//! The coordinator's rapid-response incident responder (the
//! Quadcloud: "the minute a gun shot occurs, the robots take up positions
//! outside the building"). On an [`Incident`] on `swarm/{ns}/incident` it
//! places the flying agents on the stand-off positions around the building
//! ([`swarm_core::formation_shapes::standoff`], the same slots the agents'
//! local rules use), assigns them by CAPT through its own `capt` queryable
//! and sends each agent its synchronised line ([`crate::dispatch`]).
//!
//! The agents wait a short while for that line after an incident; if the
//! coordinator is down, or no line comes, they fly the same positions on
//! the local, anonymous formation rules (`agent/src/rapid_response.rs`).

use crate::dispatch::{self, DispatchRequest, Goals, StateCache};
use anyhow::{anyhow, Result};
use std::sync::Arc;
use std::time::Duration;
use swarm_core::formation_shapes::standoff;
use swarm_proto::keys::Keys;
use swarm_proto::operator::Incident;
use swarm_proto::{plausible, DecodeStats, RejectClass};
use zenoh::Session;

/// Simulation time between the newest agent state and the common start of
/// the dispatched lines, s.
pub const LEAD_S: f64 = 0.5;
/// Peak speed of the dispatched lines, m/s (the crazyflie flies the
/// 2 m/s minimum-snap runs at centimetre accuracy).
pub const V_MAX_M_S: f64 = 2.0;

/// The dispatch the coordinator runs for an incident.
pub fn dispatch_request(inc: &Incident) -> Result<DispatchRequest, String> {
    if !(inc.radius_m.is_finite() && inc.radius_m > 0.0) {
        return Err(format!("radius_m must be > 0, got {}", inc.radius_m));
    }
    let f = standoff(
        inc.building_min_m,
        inc.building_max_m,
        inc.standoff_m,
        inc.altitude_m,
    )
    .map_err(|e| e.to_string())?;
    Ok(DispatchRequest {
        goals: Goals::Slots(f),
        radius_m: inc.radius_m,
        v_max_m_s: Some(V_MAX_M_S),
        lead_s: LEAD_S,
        query_timeout: Duration::from_secs(10),
        state_timeout: Duration::from_secs(2),
    })
}

/// Largest incident payload, bytes.
pub const MAX_INCIDENT_BYTES: usize = 4096;

/// The numbers of an incident, before [`dispatch_request`] checks its
/// geometry (the coordinator knows no scenario: generic magnitudes).
pub fn check(inc: &Incident) -> plausible::Checked {
    use plausible::{bounded, MAX_POSITION_M};
    bounded("incident.p_m", &inc.p_m, MAX_POSITION_M)?;
    bounded(
        "incident.building_min_m",
        &inc.building_min_m,
        MAX_POSITION_M,
    )?;
    bounded(
        "incident.building_max_m",
        &inc.building_max_m,
        MAX_POSITION_M,
    )?;
    bounded("incident.standoff_m", &[inc.standoff_m], MAX_POSITION_M)?;
    bounded("incident.altitude_m", &[inc.altitude_m], MAX_POSITION_M)?;
    bounded("incident.radius_m", &[inc.radius_m], MAX_POSITION_M)
}

/// Subscribe to incidents; each one is handled on its own task. Refusals
/// are counted in `stats`; the returned cache of agent states counts its own.
pub async fn serve(
    session: Session,
    keys: Keys,
    stats: Arc<std::sync::Mutex<DecodeStats>>,
) -> Result<(zenoh::pubsub::Subscriber<()>, Arc<StateCache>)> {
    let cache = Arc::new(StateCache::new(&session, &keys).await?);
    let key = keys.incident();
    let rt = tokio::runtime::Handle::current();
    let (s2, k2, key2, c2) = (session.clone(), keys.clone(), key.clone(), cache.clone());
    let sub = session
        .declare_subscriber(&key)
        .callback(move |s| {
            let Ok(mut g) = stats.lock() else { return };
            if s.payload().len() > MAX_INCIDENT_BYTES {
                let n = s.payload().len();
                g.reject(&key2, RejectClass::TooLarge, &format!("incident of {n} bytes"));
                return;
            }
            let Some(inc) = g.decode::<Incident>(&key2, &s.payload().to_bytes()) else {
                return;
            };
            let req = match check(&inc).and_then(|()| {
                dispatch_request(&inc).map_err(|e| plausible::Refusal::new(RejectClass::OutOfRange, e))
            }) {
                Ok(r) => r,
                Err(r) => {
                    g.reject(&key2, r.class, &format!("incident ignored: {}", r.reason));
                    return;
                }
            };
            drop(g);
            let cache = c2.clone();
            let (session, keys) = (s2.clone(), k2.clone());
            rt.spawn(async move {
                match dispatch::dispatch(&session, &keys, &cache, &req).await {
                    Ok(d) => tracing::info!(
                        agents = d.ids.len(),
                        t0_s = d.t0_s,
                        duration_s = d.duration_s,
                        min_separation_m = d.min_separation_m,
                        safe = d.safe,
                        "incident: stand-off positions dispatched"
                    ),
                    Err(e) => tracing::warn!(reason = %format!("{e:#}"), "incident: dispatch failed (the agents fall back to their local rules)"),
                }
            });
        })
        .await
        .map_err(|e| anyhow!("subscribing {key}: {e}"))?;
    Ok((sub, cache))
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
    fn goals_are_the_standoff_slots_for_the_flying_count() {
        let r = dispatch_request(&incident()).unwrap();
        let Goals::Slots(f) = r.goals else {
            panic!("expected slots")
        };
        let s = f.slots(10);
        for p in &s {
            // 0.8 m from the 2 m × 2 m footprint centred at (2, 0)
            let dx = ((p.x - 2.0).abs() - 1.0).max(0.0);
            let dy = (p.y.abs() - 1.0).max(0.0);
            assert!(((dx * dx + dy * dy).sqrt() - 0.8).abs() < 1e-3);
            assert_eq!(p.z, 1.6);
        }
    }

    #[test]
    fn bad_incidents_are_named() {
        let mut i = incident();
        i.radius_m = 0.0;
        assert!(dispatch_request(&i).unwrap_err().contains("radius_m"));
        let mut i = incident();
        i.standoff_m = -1.0;
        assert!(dispatch_request(&i).unwrap_err().contains("stand-off"));
    }
}
