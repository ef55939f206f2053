//! `swarm incident --at X,Y,Z (--scenario FILE | --building ...)`: publish
//! an incident report on `swarm/{ns}/incident` (rapid response, the
//! Quadcloud). The coordinator, when up, dispatches CAPT lines to the
//! stand-off positions; otherwise the agents fly them on the local rules.

use anyhow::{anyhow, bail, Context, Result};
use std::path::PathBuf;
use swarm_core::scenario::Scenario;
use swarm_net::NetArgs;
use swarm_proto::operator::Incident;
use swarm_proto::{encode, SCHEMA_VERSION};

#[derive(clap::Args, Debug)]
pub struct IncidentArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Where the incident is, `X,Y,Z`, m.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub at: Vec<f64>,
    /// Take the building from this scenario: its world box nearest to `--at`.
    #[arg(long, conflicts_with = "building")]
    pub scenario: Option<PathBuf>,
    /// The building's box `MINX,MINY,MINZ,MAXX,MAXY,MAXZ`, m.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub building: Option<Vec<f64>>,
    /// Horizontal distance of the positions from the walls, m.
    #[arg(long, default_value_t = 0.8)]
    pub standoff: f64,
    /// Altitude of the positions, m (above the roof).
    #[arg(long, default_value_t = 1.6)]
    pub altitude: f64,
    /// Robot radius for the CAPT guarantee, m.
    #[arg(long, default_value_t = 0.15)]
    pub radius: f64,
}

/// The incident the arguments describe (checked as the responders will).
pub fn incident_of(a: &IncidentArgs) -> Result<Incident> {
    let p_m = match a.at.as_slice() {
        [x, y, z] if a.at.iter().all(|v| v.is_finite()) => [*x, *y, *z],
        _ => bail!("--at needs three finite numbers X,Y,Z"),
    };
    let (building_min_m, building_max_m) = match (&a.building, &a.scenario) {
        (Some(b), _) => match b.as_slice() {
            [a0, a1, a2, b0, b1, b2] => ([*a0, *a1, *a2], [*b0, *b1, *b2]),
            _ => bail!("--building needs six numbers MINX,MINY,MINZ,MAXX,MAXY,MAXZ"),
        },
        (None, Some(path)) => {
            let sc = Scenario::load(path)?;
            let b = sc.world.nearest_box(p_m).ok_or_else(|| {
                anyhow!("scenario {} has no world box (building)", path.display())
            })?;
            (b.min_m, b.max_m)
        }
        (None, None) => bail!("give the building: --scenario FILE or --building ..."),
    };
    let inc = Incident {
        schema: SCHEMA_VERSION,
        p_m,
        building_min_m,
        building_max_m,
        standoff_m: a.standoff,
        altitude_m: a.altitude,
        radius_m: a.radius,
    };
    swarm_coordinator::incident::dispatch_request(&inc).map_err(|e| anyhow!("incident: {e}"))?;
    Ok(inc)
}

/// Publish the incident once; print it as JSON.
pub async fn send(net: &NetArgs, a: &IncidentArgs) -> Result<String> {
    let inc = incident_of(a)?;
    let key = net.keys()?.incident();
    let bytes = encode(&inc).context("encoding the incident")?;
    crate::formation_cli::publish_once(net, "swarm-incident", &key, bytes).await?;
    eprintln!("incident published on {key}");
    Ok(serde_json::to_string(&inc)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: IncidentArgs,
    }

    fn parse(args: &[&str]) -> IncidentArgs {
        Cli::try_parse_from(std::iter::once("swarm-incident").chain(args.iter().copied()))
            .expect("arguments")
            .a
    }

    #[test]
    fn the_building_is_the_scenarios_box_nearest_to_the_report() {
        let sc = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/quadcloud.toml");
        let inc = incident_of(&parse(&["--at", "2,-1.3,0", "--scenario", sc])).unwrap();
        assert_eq!(inc.building_min_m, [1.0, -1.0, 0.0]);
        assert_eq!(inc.building_max_m, [3.0, 1.0, 1.2]);
        assert_eq!((inc.standoff_m, inc.altitude_m), (0.8, 1.6));
    }

    #[test]
    fn bad_reports_are_named() {
        let e = |args: &[&str]| format!("{:#}", incident_of(&parse(args)).unwrap_err());
        assert!(e(&["--at", "1,2", "--building", "0,0,0,1,1,1"]).contains("--at"));
        assert!(e(&["--at", "1,2,0"]).contains("--scenario FILE or --building"));
        assert!(e(&["--at", "1,2,0", "--building", "0,0,0,1,1"]).contains("six numbers"));
        assert!(e(&["--at", "1,2,0", "--building", "0,0,0,1,1,2"])
            .contains("above the building's roof"));
        assert!(e(&[
            "--at",
            "1,2,0",
            "--building",
            "0,0,0,1,1,1",
            "--standoff",
            "0"
        ])
        .contains("stand-off"));
    }
}
