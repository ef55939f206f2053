//! Hostile input: while 12 robots fly the formation of `formation-shapes`
//! (shortened) with the coordinator up, a client of the run's router floods
//! every key an agent, the plant and the coordinator subscribe to, and
//! every queryable, with malformed, truncated, wrong-schema and
//! decodable-but-absurd payloads (NaN, ±1e300, negative and 1e-300
//! durations, million-point trajectories) as fast as it can (aiming at
//! 12,000 messages/s) for 20 s of wall time ([`swarm_tests::flood`]). The
//! run is lockstep, so the flood may slow it but must not change it: no
//! collision, every process alive, the accuracy figures within 10 % of the
//! same scenario run without the flood, and every refusal counted by class
//! and by process in the summary, at least 80 % of what each receiver was
//! sent. How fast the sender gets beside the running swarm is a figure of
//! the machine, measured by `cargo bench -p swarm-tests --bench flood`
//! (docs/BENCHMARKS.md), not asserted here.

use nalgebra::Vector3;
use std::collections::BTreeMap;
use swarm_tests::flood::{experiment, Experiment, Receiver, AGENTS, FLOOD_S};
use swarm_tests::formation::{convergence_time, Formation, Shape};
use swarm_tests::*;

fn circle_convergence(run: &Run) -> (f64, f64) {
    let tel = run.telemetry().expect("telemetry");
    let f = Formation::new(Shape::Circle, Vector3::new(0.0, 0.0, 1.0), 2.0, 0.0);
    let (t, fit) = convergence_time(
        &tel,
        &f,
        |_| Vector3::new(0.0, 0.0, 1.0),
        12,
        (3.0, 18.0),
        1.0,
    )
    .expect("the circle converged");
    (t - 3.0, fit.max_slot_error_m)
}

fn within_10_percent(name: &str, flooded: f64, base: f64) {
    eprintln!("{name}: flooded {flooded:.6}, unflooded {base:.6}");
    assert!(
        (flooded - base).abs() <= 0.1 * base.abs(),
        "{name}: flooded {flooded} vs unflooded {base}: more than 10 % apart"
    );
}

fn by_class(v: &serde_json::Value) -> BTreeMap<String, u64> {
    v.as_object()
        .map(|o| {
            o.iter()
                .map(|(k, n)| (k.clone(), n.as_u64().unwrap_or(0)))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn a_flood_of_hostile_input_changes_nothing() {
    let Experiment {
        base,
        run,
        sent,
        base_wall_s,
        flood_wall_s,
    } = experiment("hostile").expect("the two runs");
    eprintln!("unflooded run: {base_wall_s:.1} s of wall time; flooded run: {flood_wall_s:.1} s");
    assert_eq!(
        base.summary["rejected_messages"]["total"], 0,
        "{}",
        base.summary
    );
    eprintln!(
        "flood: {} messages in {:.2} s = {:.0} messages/s (a machine figure, measured by \
         `cargo bench -p swarm-tests --bench flood`); by receiver {:?}",
        sent.total,
        sent.wall_s,
        sent.rate(),
        sent.to
    );
    assert!(
        sent.wall_s >= FLOOD_S,
        "the run ended after {:.1} s of flood",
        sent.wall_s
    );

    // nothing changed
    let (s, b) = (&run.summary, &base.summary);
    eprintln!("flooded summary: {s}");
    assert_eq!(s["ok"], true, "{s}");
    assert_eq!(s["collisions"], 0, "{s}");
    if let Some(lost) = s.get("lost_agents") {
        assert_eq!(lost, &serde_json::json!([]), "{s}");
    }
    for e in s["exit_codes"].as_array().expect("exit codes") {
        assert_eq!(e[1], 0, "{e}: {s}");
    }
    assert_eq!(s["agents"], AGENTS, "{s}");
    assert_eq!(
        s["missed_ticks"], b["missed_ticks"],
        "missed ticks under the flood"
    );
    for field in ["est_rmse_m", "track_rmse_m"] {
        match (s[field].as_f64(), b[field].as_f64()) {
            (Some(f), Some(u)) => within_10_percent(field, f, u),
            (f, u) => assert_eq!(f, u, "{field}: flooded {f:?} vs unflooded {u:?}"),
        }
    }
    let (tc, ec) = circle_convergence(&run);
    let (tb, eb) = circle_convergence(&base);
    // The formation's neighbour messages are not part of the lockstep (each
    // robot uses what has arrived by its tick), so its convergence time
    // varies from run to run even unflooded (3.4 s and 5.9 s seen): it is
    // held to the formation's own acceptance (converged within 15 s, slot
    // error within 5 cm), flooded and unflooded alike, not to ±10 % of one
    // unflooded sample.
    eprintln!("circle convergence: flooded {tc:.2} s ({ec:.3} m), unflooded {tb:.2} s ({eb:.3} m)");
    for (name, t, e) in [("flooded", tc, ec), ("unflooded", tb, eb)] {
        assert!(
            t <= 15.0,
            "{name}: the circle took {t:.2} s to converge (<= 15 s)"
        );
        assert!(
            e <= 0.05,
            "{name}: slot error {e:.3} m at convergence (<= 5 cm)"
        );
    }

    // every refusal counted, by class and process
    let rej = &s["rejected_messages"];
    eprintln!("rejected: {rej}");
    let classes = by_class(&rej["by_class"]);
    for c in [
        "malformed",
        "schema",
        "non_finite",
        "out_of_range",
        "geofence",
        "vehicle_limit",
        "too_large",
        "stale",
        "future",
        "wrong_id",
    ] {
        assert!(
            classes.get(c).copied().unwrap_or(0) > 0,
            "no '{c}' refusal: {rej}"
        );
    }
    let process = |name: &str| by_class(&rej["by_process"][name]);
    let expect = |name: &str, want: &[&str]| {
        let got = process(name);
        for c in want {
            assert!(
                got.get(*c).copied().unwrap_or(0) > 0,
                "{name}: no '{c}': {got:?}"
            );
        }
        got.values().sum::<u64>()
    };
    let plant = expect(
        "plant",
        &[
            "malformed",
            "schema",
            "non_finite",
            "out_of_range",
            "wrong_id",
            "too_large",
        ],
    );
    let coordinator = expect(
        "coordinator",
        &[
            "malformed",
            "schema",
            "non_finite",
            "out_of_range",
            "wrong_id",
            "stale",
            "too_large",
        ],
    );
    // each message reaches its receivers once (reliable, blocking puts)
    let to = |r: Receiver| sent.to(r);
    let plant_sent = to(Receiver::Plant);
    let coord_sent = to(Receiver::Coordinator) + to(Receiver::AgentsAndCoordinator);
    eprintln!(
        "plant refused {plant} of {plant_sent}; coordinator refused {coordinator} of {coord_sent}"
    );
    assert!(plant <= plant_sent && plant as f64 >= 0.8 * plant_sent as f64);
    assert!(coordinator <= coord_sent && coordinator as f64 >= 0.8 * coord_sent as f64);
    for id in 0..AGENTS {
        let name = format!("agent-{id}");
        let n = expect(
            &name,
            &[
                "malformed",
                "schema",
                "non_finite",
                "out_of_range",
                "geofence",
                "vehicle_limit",
                "too_large",
                "stale",
                "future",
                "wrong_id",
            ],
        );
        let direct =
            to(Receiver::Agent(id)) + to(Receiver::AllAgents) + to(Receiver::AgentsAndCoordinator);
        eprintln!("{name} refused {n} (sent to it directly: {direct}, plus neighbour cells)");
        assert!(
            n as f64 >= 0.8 * direct as f64,
            "{name}: {n} < 80 % of {direct}"
        );
    }
}
