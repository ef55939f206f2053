//! CAPT dispatch from the operator's side: the dispatch itself is
//! [`swarm_coordinator::dispatch`] (shared with the coordinator's incident
//! responder); goal files are read here.

use anyhow::{bail, Context, Result};
pub use swarm_coordinator::dispatch::*;

/// Goals from a file: JSON `[[x,y,z], ...]` or `{ "goals": [[x,y,z], ...] }`,
/// or TOML `goals = [[x,y,z], ...]`.
pub fn read_goals(path: &std::path::Path) -> Result<Vec<[f64; 3]>> {
    #[derive(serde::Deserialize)]
    struct File {
        goals: Vec<[f64; 3]>,
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let goals = if path.extension().is_some_and(|e| e == "toml") {
        toml::from_str::<File>(&text)
            .with_context(|| format!("{}: expected goals = [[x, y, z], ...]", path.display()))?
            .goals
    } else {
        match serde_json::from_str::<Vec<[f64; 3]>>(&text) {
            Ok(g) => g,
            Err(_) => {
                serde_json::from_str::<File>(&text)
                    .with_context(|| {
                        format!(
                            "{}: expected [[x, y, z], ...] or {{\"goals\": [[x, y, z], ...]}}",
                            path.display()
                        )
                    })?
                    .goals
            }
        }
    };
    if goals.is_empty() {
        bail!("{}: no goals", path.display());
    }
    if let Some(i) = goals.iter().position(|g| g.iter().any(|x| !x.is_finite())) {
        bail!("{}: goal {i} is not finite", path.display());
    }
    Ok(goals)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_files_in_every_format() {
        let dir = std::env::temp_dir().join(format!("capt-goals-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cases = [
            ("a.json", "[[1,2,3],[4,5,6.5]]"),
            ("b.json", "{\"goals\": [[1,2,3],[4,5,6.5]]}"),
            ("c.toml", "goals = [[1.0,2.0,3.0],[4.0,5.0,6.5]]"),
        ];
        for (name, text) in cases {
            let p = dir.join(name);
            std::fs::write(&p, text).unwrap();
            assert_eq!(
                read_goals(&p).unwrap(),
                vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.5]],
                "{name}"
            );
        }
        let p = dir.join("bad.json");
        std::fs::write(&p, "[[1,2]]").unwrap();
        let e = format!("{:#}", read_goals(&p).unwrap_err());
        assert!(e.contains("expected"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
