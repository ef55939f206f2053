//! The README's quick start, exactly as a new user runs it.
//!
//! `cargo test --workspace` unifies the features of every member, so a crate
//! that compiles only with a feature some other member happens to enable
//! passes there and fails for a user who runs `cargo run -p swarm-deploy`.
//! These tests build each binary crate on its own (per-package feature
//! resolution) and run the README's own run command line, read from
//! README.md, so the README and the code cannot drift apart.

use std::path::Path;
use std::process::Command;
use swarm_tests::*;

/// The binary crates the launcher starts (CONTRACT "Processes and
/// binaries"). The launcher's own crate, `swarm-deploy`, is not checked
/// here: the README test below builds it with `cargo run -p swarm-deploy`,
/// which resolves its features on its own and compiles it for real.
const BINARY_CRATES: [&str; 3] = ["swarm-plant", "swarm-agent", "swarm-coordinator"];

/// The commands of the README's quick-start block, comments stripped.
fn quick_start_commands() -> Vec<String> {
    let readme = std::fs::read_to_string(workspace().join("README.md")).expect("README.md");
    let section = readme
        .split("## Quick start")
        .nth(1)
        .expect("README.md has a '## Quick start' section");
    let block = section
        .split("```")
        .nth(1)
        .expect("the quick start has a code block");
    block
        .lines()
        .skip(1) // the fence's language tag
        .map(|l| match l.find(" #") {
            Some(i) => l[..i].trim(),
            None => l.trim(),
        })
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(str::to_string)
        .collect()
}

fn cargo() -> std::ffi::OsString {
    std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into())
}

/// `cargo ARGS` as a command, the program replaced by this test's cargo.
fn cargo_command(line: &str) -> Command {
    let mut words = line.split_whitespace();
    assert_eq!(words.next(), Some("cargo"), "not a cargo command: {line}");
    let mut cmd = Command::new(cargo());
    swarm_core::cargo_env::scrub_package_environment(&mut cmd);
    cmd.args(words).current_dir(workspace());
    cmd
}

#[test]
fn the_quick_start_has_two_commands_and_ci_runs_the_second() {
    let cmds = quick_start_commands();
    assert_eq!(
        cmds.len(),
        2,
        "the quick start must have exactly two commands: {cmds:?}"
    );
    assert!(
        cmds[0].starts_with("cargo run"),
        "first command: {}",
        cmds[0]
    );
    assert!(
        cmds[0].contains("demo"),
        "the first command runs the demo: {}",
        cmds[0]
    );
    let ci = std::fs::read_to_string(workspace().join(".ci/run")).expect(".ci/run");
    let exec = ci
        .lines()
        .map(str::trim)
        .find(|l| !l.starts_with('#') && l.contains("cargo"))
        .expect(".ci/run runs cargo");
    assert!(
        exec.ends_with(cmds[1].as_str()),
        ".ci/run ('{exec}') must run the README's test command ('{}')",
        cmds[1]
    );
}

/// Each binary crate compiles on its own (`cargo check -p X`: per-package
/// feature resolution, as `cargo run -p X` resolves it; the feature pins
/// in `libs/net/Cargo.toml` keep the three graphs' shared dependencies
/// alike, so zenoh is checked once, not once per crate). A check, not a
/// build: each package's feature set compiles its own variant of the
/// dependency graph, and type-checking it is what finds a missing feature;
/// the README test below links and runs the launcher's graph for real.
#[test]
fn every_binary_crate_compiles_on_its_own() {
    let mut failed = Vec::new();
    for krate in BINARY_CRATES {
        let out = cargo_command("cargo check")
            .args(["--quiet", "--bins", "-p", krate])
            .output()
            .expect("running cargo build");
        if !out.status.success() {
            failed.push(format!(
                "cargo check --bins -p {krate}:\n{}",
                String::from_utf8_lossy(&out.stderr)
            ));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

/// The README's run command, as written, with a small swarm on a private
/// port: it builds what it needs and flies a clean run.
#[test]
fn the_readme_run_command_flies_a_small_swarm() {
    let run = &quick_start_commands()[0];
    let net = Net::new("readme");
    let out_dir = tempdir("readme").unwrap();
    let mut cmd = cargo_command(run);
    cmd.args(["--agents", "3", "--json", "--out"])
        .arg(&out_dir)
        .args(net.args())
        .env_remove("SWARM_BIN_DIR");
    let output = cmd.output().expect("running the README's command");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "`{run}` failed ({}):\n{stdout}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    let last = stdout.lines().last().expect("a summary line");
    let s: serde_json::Value = serde_json::from_str(last).expect("summary JSON");
    for field in CONTRACT_SUMMARY_FIELDS {
        assert!(s.get(field).is_some(), "summary lacks {field}: {s}");
    }
    assert_eq!(s["agents"], 3, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    assert_eq!(s["collisions"], 0, "{s}");
    // the demo flies its figure eight on the default estimator: centimetres
    let track = s["track_rmse_m"].as_f64().unwrap_or(f64::NAN);
    assert!(track < 0.05, "tracking RMSE {track} m: {s}");
    let dir = Path::new(s["run_dir"].as_str().expect("run_dir"));
    for file in ["summary.json", "telemetry.csv", "paths.png"] {
        assert!(
            dir.join(file).is_file(),
            "{} missing",
            dir.join(file).display()
        );
    }
}
