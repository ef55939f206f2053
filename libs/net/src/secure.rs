//! The secured deployment (CONTRACT "Secured deployment", `docs/SECURITY.md`):
//! mutual TLS on every link and the router's access control by certificate
//! common name.
//!
//! A key directory (`swarm keys init DIR`) holds the authority `ca.pem` and
//! one `NAME.pem` / `NAME.key` per identity. Every process presents its own
//! identity's certificate and accepts only peers signed by `ca.pem`; the
//! router (the launcher's, or any process started with `--listen` and
//! `--secure`) enforces [`access_control`]: default deny, then one policy
//! per identity that lists what it may publish, declare and answer.
//!
//! Zenoh's access control filters messages on the router's faces, ingress
//! (what a client sends) and egress (what the router forwards to it). The
//! rules here restrict ingress per identity and allow egress of the
//! namespace to every named identity: a client receives only what it was
//! allowed to subscribe to, and what others were allowed to publish. The
//! router's own session (the launcher) is not behind a face, so its commands
//! and queries are not filtered. Traps checked by `tests/tests/secure.rs`:
//! a certificate whose common name matches no subject gets the default
//! (deny); declarations (subscribers, queryables, liveliness tokens and
//! subscribers) need rules of their own; a query needs `query` on the way
//! in and `reply` from the queryable's side; and only clients of this one
//! router are covered (scouting stays off, see the crate docs).

use anyhow::{bail, Context, Result};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use swarm_proto::Keys;

/// The fixed identities besides `agent-{id}` (CONTRACT).
pub const ROUTER: &str = "router";
pub const PLANT: &str = "plant";
pub const COORDINATOR: &str = "coordinator";
pub const OPERATOR: &str = "operator";

/// The identity of agent `id`.
pub fn agent_identity(id: u32) -> String {
    format!("agent-{id}")
}

/// The files of one identity in a key directory.
#[derive(Debug, Clone)]
pub struct IdentityFiles {
    pub ca: PathBuf,
    pub certificate: PathBuf,
    pub private_key: PathBuf,
}

impl IdentityFiles {
    /// The files of `identity` in `dir`; an error naming the first missing one
    /// (and how to create it).
    pub fn of(dir: &Path, identity: &str) -> Result<Self> {
        swarm_proto::keys::validate_chunk("identity", identity)?;
        let files = Self {
            ca: dir.join("ca.pem"),
            certificate: dir.join(format!("{identity}.pem")),
            private_key: dir.join(format!("{identity}.key")),
        };
        for f in [&files.ca, &files.certificate, &files.private_key] {
            if !f.is_file() {
                bail!(
                    "--secure {}: {} is missing (create the keys with `swarm keys init {} \
                     --agents N`, N above every agent id)",
                    dir.display(),
                    f.display(),
                    dir.display()
                );
            }
        }
        Ok(files)
    }
}

/// Agent ids with a certificate in `dir` (`agent-{id}.pem` and `.key`), sorted.
pub fn agent_ids_in(dir: &Path) -> Result<Vec<u32>> {
    let mut ids = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("--secure {}: reading", dir.display()))?;
    for e in entries {
        let name = e?.file_name();
        let Some(id) = name
            .to_str()
            .and_then(|n| n.strip_prefix("agent-"))
            .and_then(|n| n.strip_suffix(".pem"))
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        if dir.join(format!("agent-{id}.key")).is_file() {
            ids.push(id);
        }
    }
    ids.sort_unstable();
    Ok(ids)
}

/// Every ACL message type of Zenoh 1.10 (for the egress rule).
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn rule(id: &str, flow: &str, messages: &[&str], keys: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": keys,
    })
}

/// The router's `access_control` configuration for namespace `keys` and the
/// agents `agent_ids`: default deny; per identity (by certificate common
/// name) what it may send into the router:
/// - every identity: subscribe to agent states and the plant's clock and
///   events, query the coordinator, watch liveliness; receive (egress) anything
///   of the namespace that passed its sender's rules;
/// - `plant`: sensor frames, clock and events, its `plant/control`
///   queryable, its liveliness token, the agents' actuators and tokens;
/// - `agent-{id}`: its own `actuators` and `state`, the neighbour cells
///   (publish and subscribe), its sensor frames and commands, the broadcast
///   commands and incidents, its own liveliness token;
/// - `coordinator`: its queryables and replies, the per-robot commands of
///   its assignments (`agent/*/command`, never the broadcast or incidents),
///   incidents (subscribe), its liveliness token;
/// - `operator`: every command and incident, queries of `plant/control`;
/// - `router`: everything (another router of the same deployment).
pub fn access_control(keys: &Keys, agent_ids: &[u32]) -> Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut subject = |id: String, cn: &str| {
        subjects.push(json!({ "id": id, "cert_common_names": [cn] }));
        id
    };
    let (ing, egr) = ("ingress", "egress");

    // Everyone named.
    rules.push(rule("egress-all", egr, &ALL_MESSAGES, &[keys.all()]));
    rules.push(rule(
        "read",
        ing,
        &["declare_subscriber"],
        &[
            keys.agent_state_all(),
            keys.plant_clock(),
            keys.plant_events(),
        ],
    ));
    rules.push(rule(
        "query-coordinator",
        ing,
        &["query"],
        &[keys.coordinator_all()],
    ));
    rules.push(rule(
        "watch-liveliness",
        ing,
        &["declare_liveliness_subscriber", "liveliness_query"],
        &[keys.alive_all()],
    ));
    let common = [
        "egress-all",
        "read",
        "query-coordinator",
        "watch-liveliness",
    ];

    // The plant.
    rules.push(rule(
        "plant-publish",
        ing,
        &["put"],
        &[
            keys.agent_sensors_all(),
            keys.plant_clock(),
            keys.plant_events(),
        ],
    ));
    rules.push(rule(
        "plant-listen",
        ing,
        &["declare_subscriber"],
        &[keys.agent_actuators_all()],
    ));
    rules.push(rule(
        "plant-control",
        ing,
        &["declare_queryable", "reply"],
        &[keys.plant_control()],
    ));
    rules.push(rule(
        "plant-token",
        ing,
        &["liveliness_token"],
        &[keys.plant_alive()],
    ));
    let s = subject("plant".into(), PLANT);
    policies.push(policy(
        s,
        &common,
        &[
            "plant-publish",
            "plant-listen",
            "plant-control",
            "plant-token",
        ],
    ));

    // The coordinator.
    rules.push(rule(
        "coordinator-serve",
        ing,
        &["declare_queryable", "reply"],
        &[keys.coordinator_all()],
    ));
    rules.push(rule(
        "coordinator-assign",
        ing,
        &["put"],
        &[keys.agent_command_all()],
    ));
    rules.push(rule(
        "coordinator-listen",
        ing,
        &["declare_subscriber"],
        &[keys.incident()],
    ));
    rules.push(rule(
        "coordinator-token",
        ing,
        &["liveliness_token"],
        &[keys.coordinator_alive()],
    ));
    let s = subject("coordinator".into(), COORDINATOR);
    policies.push(policy(
        s,
        &common,
        &[
            "coordinator-serve",
            "coordinator-assign",
            "coordinator-listen",
            "coordinator-token",
        ],
    ));

    // The operator.
    rules.push(rule(
        "operator-command",
        ing,
        &["put"],
        &[
            keys.agent_command_all(),
            keys.broadcast_command(),
            keys.incident(),
        ],
    ));
    rules.push(rule(
        "operator-control",
        ing,
        &["query"],
        &[keys.plant_control()],
    ));
    let s = subject("operator".into(), OPERATOR);
    policies.push(policy(
        s,
        &common,
        &["operator-command", "operator-control"],
    ));

    // Another router of the deployment relays for its own clients.
    rules.push(rule("router-all", ing, &ALL_MESSAGES, &[keys.all()]));
    let s = subject("router".into(), ROUTER);
    policies.push(policy(s, &common, &["router-all"]));

    // Every agent: its own keys only.
    for &id in agent_ids {
        let own = format!("agent-{id}");
        rules.push(rule(
            &format!("{own}-publish"),
            ing,
            &["put"],
            &[
                keys.agent_actuators(id),
                keys.agent_state(id),
                keys.cell_state_all(),
            ],
        ));
        rules.push(rule(
            &format!("{own}-listen"),
            ing,
            &["declare_subscriber"],
            &[
                keys.agent_sensors(id),
                keys.agent_command(id),
                keys.broadcast_command(),
                keys.incident(),
                keys.cell_state_all(),
            ],
        ));
        rules.push(rule(
            &format!("{own}-token"),
            ing,
            &["liveliness_token"],
            &[keys.agent_alive(id)],
        ));
        let s = subject(own.clone(), &own);
        let (p, l, t) = (
            format!("{own}-publish"),
            format!("{own}-listen"),
            format!("{own}-token"),
        );
        policies.push(policy(s, &common, &[p.as_str(), l.as_str(), t.as_str()]));
    }

    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

fn policy(subject: String, common: &[&str], own: &[&str]) -> Value {
    let rules: Vec<&str> = common.iter().chain(own.iter()).copied().collect();
    json!({ "id": format!("{subject}-policy"), "rules": rules, "subjects": [subject] })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rules_parse_as_zenoh_access_control_and_name_every_identity() {
        let keys = Keys::new("t").unwrap();
        let acl = access_control(&keys, &[0, 3]);
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &acl.to_string())
            .expect("zenoh accepts the generated rules");
        let names: Vec<String> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["cert_common_names"][0].as_str().unwrap().to_string())
            .collect();
        for n in [
            "plant",
            "coordinator",
            "operator",
            "router",
            "agent-0",
            "agent-3",
        ] {
            assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
        }
        // agent-3 may publish its own state, not agent 0's.
        let rules = acl["rules"].as_array().unwrap();
        let pubs = rules.iter().find(|r| r["id"] == "agent-3-publish").unwrap();
        let keys3: Vec<&str> = pubs["key_exprs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        assert!(keys3.contains(&"swarm/t/agent/3/state"));
        assert!(!keys3.iter().any(|k| k.contains("agent/0/")));
        assert!(!keys3.iter().any(|k| k.contains("agents/command")));
    }

    #[test]
    fn a_missing_identity_file_is_named() {
        let dir = std::env::temp_dir().join(format!("swarm-net-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("ca.pem"), "x").unwrap();
        std::fs::write(dir.join("agent-2.pem"), "x").unwrap();
        std::fs::write(dir.join("agent-2.key"), "x").unwrap();
        std::fs::write(dir.join("agent-5.pem"), "x").unwrap();
        let e = IdentityFiles::of(&dir, "agent-5").unwrap_err().to_string();
        assert!(e.contains("agent-5.key"), "{e}");
        assert!(IdentityFiles::of(&dir, "agent-2").is_ok());
        assert_eq!(agent_ids_in(&dir).unwrap(), vec![2]);
        assert!(IdentityFiles::of(&dir, "../x").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
