//! The repository stands alone: no tracked file links outside it, names a
//! development machine's absolute path, or speaks of tracker issues and the
//! team's internal source notes. Text a user of the project cannot follow
//! is a defect; this test finds it by a scan of every tracked text file.

use std::path::{Path, PathBuf};
use std::process::Command;
use swarm_tests::workspace;

/// Tracked files (`git ls-files`), or every file under the workspace when
/// the tree is not a git checkout (a source archive).
fn tracked_files(root: &Path) -> Vec<PathBuf> {
    let git = Command::new("git")
        .current_dir(root)
        .args(["ls-files", "-z"])
        .output();
    if let Ok(out) = git {
        if out.status.success() && !out.stdout.is_empty() {
            return out
                .stdout
                .split(|b| *b == 0)
                .filter(|s| !s.is_empty())
                .map(|s| root.join(String::from_utf8_lossy(s).as_ref()))
                .collect();
        }
    }
    let mut files = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            let name = e.file_name();
            if name == "target" || name == ".git" || name == "runs" {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push(p);
            }
        }
    }
    files
}

/// What a shipped line must not say, and why. The patterns are assembled
/// from pieces so that this file does not match itself.
fn forbidden() -> Vec<(String, &'static str)> {
    let up = "..";
    vec![
        (format!("{up}/shared"), "a link outside the repository"),
        (
            format!("shared/{}", "seeds"),
            "a path to internal source notes",
        ),
        (
            format!("/{}/", "work"),
            "an absolute path of a development machine",
        ),
        (
            format!("/{}/", "home"),
            "an absolute path of a development machine",
        ),
        (
            format!("/{}/", "Users"),
            "an absolute path of a development machine",
        ),
        (format!("the {}'s", "seed"), "internal source notes"),
        (format!("the {}", "brief"), "internal planning documents"),
    ]
}

/// `issue N`, `issues N`, `task N` (tracker numbers), any case.
fn names_a_tracker_issue(line: &str) -> bool {
    let lower = line.to_lowercase();
    let bytes = lower.as_bytes();
    for word in ["issue", "task"] {
        let mut from = 0;
        while let Some(i) = lower[from..].find(word) {
            let start = from + i;
            let before_ok = start == 0 || !bytes[start - 1].is_ascii_alphanumeric();
            let mut j = start + word.len();
            if bytes.get(j) == Some(&b's') {
                j += 1;
            }
            while bytes.get(j) == Some(&b' ') || bytes.get(j) == Some(&b'#') {
                j += 1;
            }
            if before_ok && j > start + word.len() && bytes.get(j).is_some_and(u8::is_ascii_digit) {
                return true;
            }
            from = start + word.len();
        }
    }
    false
}

#[test]
fn the_tracker_pattern_matches_what_it_should() {
    // built from pieces, so that this file does not match itself
    let (issue, task) = ("issue", "task");
    assert!(names_a_tracker_issue(&format!("Formations ({issue} 6)")));
    assert!(names_a_tracker_issue(&format!(
        "see {} #12 for this",
        "Issue"
    )));
    assert!(names_a_tracker_issue(&format!("{issue}s 4 and 5")));
    assert!(names_a_tracker_issue(&format!("{task} 3 of the list")));
    assert!(!names_a_tracker_issue(&format!(
        "a known {issue}: 6 robots"
    )));
    assert!(!names_a_tracker_issue(&format!("t{issue} 5")));
    assert!(!names_a_tracker_issue("the seeds 1-3"));
}

#[test]
fn no_shipped_file_points_outside_the_repository() {
    let root = workspace().canonicalize().expect("workspace root");
    let files = tracked_files(&root);
    assert!(
        files.len() > 50,
        "only {} files found under {}",
        files.len(),
        root.display()
    );
    let forbidden = forbidden();
    let mut found = Vec::new();
    for f in &files {
        if f.file_name().is_some_and(|n| n == "Cargo.lock") {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(f) else {
            continue; // binary file
        };
        let rel = f.strip_prefix(&root).unwrap_or(f).display().to_string();
        for (n, line) in text.lines().enumerate() {
            for (pat, why) in &forbidden {
                if line.contains(pat.as_str()) {
                    found.push(format!("{rel}:{}: {why}: {}", n + 1, line.trim()));
                }
            }
            if names_a_tracker_issue(line) {
                found.push(format!("{rel}:{}: a tracker issue: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "{} shipped line(s) a user of the repository cannot follow:\n{}",
        found.len(),
        found.join("\n")
    );
}

/// The workspace crates `package` links (normal dependencies, resolved for
/// that package alone, as `cargo build -p package` does), by `cargo tree`.
fn linked_workspace_crates(package: &str) -> Vec<String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    swarm_core::cargo_env::scrub_package_environment(&mut cmd);
    let out = cmd
        .current_dir(workspace())
        .args(["tree", "-p", package, "-e", "normal", "--prefix", "none"])
        .output()
        .expect("running cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut crates: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| c.starts_with("swarm-"))
        .map(str::to_string)
        .collect();
    crates.sort();
    crates.dedup();
    crates
}

#[test]
fn each_crate_links_only_the_domains_it_uses() {
    let deploy = linked_workspace_crates("swarm-deploy");
    eprintln!("swarm-deploy links {deploy:?}");
    // the launcher plans (swarm plan) and runs the coordinator's dispatch,
    // but has no formation, ground-robot, agent or plant code in it
    assert!(
        deploy.contains(&"swarm-multirotor".to_string()),
        "{deploy:?}"
    );
    for absent in [
        "swarm-formation",
        "swarm-ground",
        "swarm-agent",
        "swarm-plant",
    ] {
        assert!(
            !deploy.iter().any(|c| c == absent),
            "swarm-deploy links {absent}: {deploy:?}"
        );
    }
    // the domain libraries never import each other
    for (lib, others) in [
        ("swarm-multirotor", ["swarm-formation", "swarm-ground"]),
        ("swarm-formation", ["swarm-multirotor", "swarm-ground"]),
        ("swarm-ground", ["swarm-multirotor", "swarm-formation"]),
    ] {
        let linked = linked_workspace_crates(lib);
        for o in others {
            assert!(
                !linked.iter().any(|c| c == o),
                "{lib} links {o}: {linked:?}"
            );
        }
        // and no Zenoh or network code
        assert!(
            !linked.iter().any(|c| c == "swarm-net"),
            "{lib}: {linked:?}"
        );
    }
    // the plant links swarm-multirotor for its planner only: it derives the
    // commanded path of a `fly_waypoints` step itself, to score tracking
    // against it (sim-plant/src/commanded.rs; docs/ARCHITECTURE.md)
    let plant = linked_workspace_crates("swarm-plant");
    assert!(plant.contains(&"swarm-multirotor".to_string()), "{plant:?}");
    for absent in ["swarm-agent", "swarm-formation", "swarm-ground"] {
        assert!(
            !plant.iter().any(|c| c == absent),
            "swarm-plant links {absent}: {plant:?}"
        );
    }
}
