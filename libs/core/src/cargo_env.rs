//! Running `cargo` from a program that cargo itself started.
//!
//! `cargo run` and `cargo test` give the program they start the package's
//! build variables (`CARGO_PKG_NAME`, `CARGO_MANIFEST_DIR`, `OUT_DIR`, ...).
//! A nested `cargo build` inherits them, and some build scripts (`ring`,
//! under Zenoh's TLS links) declare `rerun-if-env-changed` on exactly those
//! names: the nested build then sees "changed" variables, reruns the build
//! script and recompiles everything above it (rustls, quinn, the whole of
//! Zenoh), and the next plain build recompiles it all back. Removing the
//! inherited variables makes the nested build see the environment the
//! outer one saw.

use std::process::Command;

/// Prefixes of the variables cargo sets for a package it builds or runs.
const INHERITED_PREFIXES: [&str; 5] = [
    "CARGO_PKG_",
    "CARGO_MANIFEST_",
    "CARGO_CRATE_",
    "CARGO_BIN_",
    "CARGO_PRIMARY_PACKAGE",
];

/// Whole names cargo sets for a package it builds or runs.
const INHERITED_NAMES: [&str; 2] = ["OUT_DIR", "CARGO_TARGET_TMPDIR"];

/// Whether `name` is a variable cargo sets for the package it runs (and so
/// one that a nested `cargo` must not inherit).
pub fn is_inherited_package_variable(name: &str) -> bool {
    INHERITED_NAMES.contains(&name) || INHERITED_PREFIXES.iter().any(|p| name.starts_with(p))
}

/// Remove from `cmd` every variable of the calling package's build
/// environment (see the module comment); `CARGO`, `CARGO_HOME` and
/// `CARGO_TARGET_DIR` are kept.
pub fn scrub_package_environment(cmd: &mut Command) -> &mut Command {
    for (name, _) in std::env::vars_os() {
        if name.to_str().is_some_and(is_inherited_package_variable) {
            cmd.env_remove(&name);
        }
    }
    cmd
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn package_variables_are_removed_and_cargo_settings_kept() {
        for name in [
            "CARGO_PKG_NAME",
            "CARGO_MANIFEST_DIR",
            "OUT_DIR",
            "CARGO_BIN_EXE_swarm",
        ] {
            assert!(is_inherited_package_variable(name), "{name}");
        }
        for name in [
            "CARGO",
            "CARGO_HOME",
            "CARGO_TARGET_DIR",
            "PATH",
            "RUST_LOG",
        ] {
            assert!(!is_inherited_package_variable(name), "{name}");
        }
    }
}
