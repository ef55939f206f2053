//! The hostile-input flood as a benchmark: how fast the flood client gets
//! beside the running 12-robot swarm (messages/s, the sender's own count),
//! what the flood costs the run in wall time, and the refusals counted.
//! The behaviour under the same flood is asserted by `tests/tests/hostile.rs`.
//!
//! `cargo bench -p swarm-tests --bench flood [-- --repeat N]` prints one JSON
//! object per repetition on stdout and a table on stderr.

use anyhow::{bail, Context, Result};
use swarm_tests::flood::{experiment, TARGET_RATE};

fn main() -> Result<()> {
    let mut repeat = 1usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        // cargo bench passes --bench; other harness flags are not ours
        if a == "--repeat" {
            repeat = args
                .next()
                .context("--repeat needs a count")?
                .parse()
                .context("--repeat: not a count")?;
        }
    }
    if repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    eprintln!("| run | messages | flood s | messages/s | refused | flooded run s | unflooded run s | ok |");
    eprintln!("|---|---|---|---|---|---|---|---|");
    for k in 0..repeat {
        let e = experiment(&format!("bench-flood-{k}"))?;
        let refused = e.run.summary["rejected_messages"]["total"]
            .as_u64()
            .unwrap_or(0);
        let ok = e.run.summary["ok"] == true && e.run.summary["collisions"] == 0;
        println!(
            "{}",
            serde_json::json!({
                "messages": e.sent.total,
                "flood_s": e.sent.wall_s,
                "rate_msg_s": e.sent.rate(),
                "sender_aim_msg_s": TARGET_RATE,
                "refused": refused,
                "flooded_run_s": e.flood_wall_s,
                "unflooded_run_s": e.base_wall_s,
                "ok": ok,
            })
        );
        eprintln!(
            "| {k} | {} | {:.1} | {:.0} | {refused} | {:.1} | {:.1} | {ok} |",
            e.sent.total,
            e.sent.wall_s,
            e.sent.rate(),
            e.flood_wall_s,
            e.base_wall_s
        );
    }
    Ok(())
}
