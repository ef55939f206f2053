//! What the node does with each input: joins, actuators, departures and
//! control queries, checked by the [`Plant`](crate::plant::Plant) and
//! counted in the message statistics when refused.

use super::endpoints::Input;
use super::{reply, Node};
use swarm_proto::agent_to_plant::AgentToPlant;
use swarm_proto::plant::PlantRequest;
use swarm_proto::plausible::{self, MAX_ACTUATOR_BYTES};
use swarm_proto::{encode, RejectClass};

impl Node {
    /// Handle one input of the channel.
    pub(super) async fn handle(&mut self, input: Input) {
        match input {
            Input::Oversize(key, n) => {
                self.stats.reject(
                    &key,
                    RejectClass::TooLarge,
                    &format!("payload of {n} bytes"),
                );
            }
            Input::Actuators(key, bytes) => self.on_message(&key, &bytes).await,
            Input::Alive(id, up) => {
                if !up && self.barrier.leave(id).is_some() {
                    self.on_departure(id).await;
                }
            }
            Input::Control(q) => self.on_control(q).await,
        }
    }

    /// Agent `id` left the barrier: as a `kill_agents` step asked (its
    /// vehicle leaves the world), or lost (its vehicle stays, see
    /// [`crate::plant::Plant::lose`]).
    async fn on_departure(&mut self, id: u32) {
        let tick = self.plant.current_tick();
        if self.asked.asked(id, self.plant.time()) {
            tracing::info!(id, tick, "agent left");
            let e = self.plant.leave(id);
            self.publish_event(&e).await;
        } else if let Some(e) = self.plant.lose(id, true) {
            tracing::error!(id, tick, "robot lost: its agent left unasked");
            self.publish_event(&e).await;
        }
    }

    /// A join or the actuators of an agent.
    async fn on_message(&mut self, key: &str, bytes: &[u8]) {
        let Some(msg) = self.stats.decode::<AgentToPlant>(key, bytes) else {
            return;
        };
        let id = match &msg {
            AgentToPlant::Join(j) => j.id,
            AgentToPlant::Actuators(a) => a.id,
        };
        if self.keys.agent_id_of(key) != Some(id) {
            let reason = format!("id = {id} on the key {key}");
            self.stats.reject(key, RejectClass::WrongId, &reason);
            return;
        }
        match msg {
            AgentToPlant::Join(j) => {
                if let Err(r) = self.plant.admit_join(j.id, &j.vehicle) {
                    self.stats.reject(key, r.class, &r.reason);
                } else if self.barrier.join(j.id, self.plant.idle_command(j.id)) {
                    let joined = self.plant.join(j.id);
                    if let Err(e) = joined.entered {
                        tracing::warn!(id = j.id, error = %e, "cannot add the vehicle");
                    }
                    tracing::info!(id = j.id, tick = self.plant.current_tick(), "agent joined");
                    self.publish_event(&joined.event).await;
                }
            }
            AgentToPlant::Actuators(mut a) => {
                let admitted = plausible::tick_compute(a.last_tick_compute_us)
                    .and_then(|()| self.plant.admit(&mut a));
                if let Err(r) = admitted {
                    self.stats.reject(key, r.class, &r.reason);
                    return;
                }
                // late answers too: a stalled tick is reported by the
                // answer after it, which may itself be late
                self.compute_us.extend(a.last_tick_compute_us);
                if self
                    .barrier
                    .answer(a.id, a.tick, self.plant.current_tick(), a.command)
                {
                    if let Some(sent) = self.sent_at.get(&a.id) {
                        self.latencies_us.push(sent.elapsed().as_secs_f64() * 1e6);
                    }
                    self.answers.insert(a.id, a.telemetry);
                }
            }
        }
    }

    /// A report or stop request.
    async fn on_control(&mut self, q: zenoh::query::Query) {
        let key = q.key_expr().as_str().to_string();
        let req: Option<PlantRequest> = match q.payload() {
            Some(p) if p.len() > MAX_ACTUATOR_BYTES => {
                let reason = format!("request of {} bytes", p.len());
                self.stats.reject(&key, RejectClass::TooLarge, &reason);
                None
            }
            Some(p) => match swarm_proto::codec::decode_unversioned(&p.to_bytes()) {
                Ok(r) => Some(r),
                Err(e) => {
                    self.stats.reject(&key, e.class(), &e);
                    None
                }
            },
            None => {
                let reason = "request without payload";
                self.stats.reject(&key, RejectClass::Malformed, &reason);
                None
            }
        };
        match req {
            Some(PlantRequest::Stop { .. }) => {
                self.stop_requested = true;
                self.pending_stop.push(q);
            }
            Some(PlantRequest::Report { .. }) => {
                let mut r = self.plant.report(false);
                r.wall_time_s = self.started.elapsed().as_secs_f64();
                r.malformed = self.stats.total();
                reply(q, &r).await;
            }
            None => {
                let error = "expected a PlantRequest (report or stop)".into();
                let bytes = encode(&swarm_proto::coordinator::ErrorReply { error });
                let _ = q.reply_err(bytes.unwrap_or_default()).await;
            }
        }
    }
}
