//! The rules every operator command must satisfy whoever sends it: finite
//! numbers, positive durations, sizes and speeds, a non-empty bounded
//! waypoint list, a well-formed formation. One place for them: the
//! scenario loader checks the agent actions of a mission with [`validate`]
//! (so a bad file fails at load time) and the agent checks every command it
//! receives with the same function. The physical limits of a vehicle and
//! the flight volume are the agent's (`agent/src/command_limits.rs`).

use crate::formation_shapes::{Formation, Shape};
use nalgebra::Vector3;
use swarm_proto::operator::{CommandKind, CommandWaypoint, RollPass};

/// Largest number of waypoints of one `fly_waypoints` command.
pub const MAX_WAYPOINTS: usize = 1000;

/// Reject a command with non-finite or out-of-range numbers; the message
/// names the offending field.
pub fn validate(cmd: &CommandKind) -> Result<(), String> {
    match cmd {
        CommandKind::Takeoff {
            height_m,
            duration_s,
        } => {
            positive("height_m", *height_m)?;
            positive("duration_s", *duration_s)
        }
        CommandKind::Land { duration_s } => positive("duration_s", *duration_s),
        CommandKind::Hover => Ok(()),
        CommandKind::GoTo { p, yaw, duration_s } => {
            if !finite(p) || !yaw.is_finite() {
                return Err("go_to: p and yaw must be finite".into());
            }
            positive("duration_s", *duration_s)
        }
        CommandKind::FollowTrajectory { trajectory } => {
            trajectory.validate().map_err(|e| e.to_string())
        }
        CommandKind::Circle {
            center,
            radius_m,
            period_s,
            laps,
            ramp_s,
        } => {
            if !finite(center) {
                return Err("circle: center must be finite".into());
            }
            positive("radius_m", *radius_m)?;
            periodic(*period_s, *laps, *ramp_s)
        }
        CommandKind::FigureEight {
            center,
            size_m,
            period_s,
            laps,
            ramp_s,
        } => {
            if !finite(center) || !finite(size_m) {
                return Err("figure_eight: center and size_m must be finite".into());
            }
            periodic(*period_s, *laps, *ramp_s)
        }
        CommandKind::FlyWaypoints {
            waypoints,
            v_max_m_s,
            a_max_m_s2,
            max_thrust_fraction,
            refine_times: _,
        } => fly_waypoints(waypoints, *v_max_m_s, *a_max_m_s2, *max_thrust_fraction),
        CommandKind::Formation {
            shape,
            scale_m,
            center_m,
            yaw_rad,
            aspect,
            corner,
            leaders: _,
            path_to_m,
            speed_m_s,
        } => {
            let f = Formation::new(
                Shape::named(*shape, *aspect, *corner),
                Vector3::from(*center_m),
                *scale_m,
                *yaw_rad,
            );
            formation(&f, *path_to_m, *speed_m_s)
        }
        CommandKind::RollPass(r) => roll_pass(r),
    }
}

/// A formation request: the shape with its pose and scale
/// ([`Formation::validate`]), a finite end of the centre's path and a
/// positive cruise speed. The formation behaviour checks its requests
/// with this too.
pub fn formation(f: &Formation, path_to_m: Option<[f64; 3]>, speed_m_s: f64) -> Result<(), String> {
    f.validate().map_err(|e| e.to_string())?;
    if let Some(to) = path_to_m {
        if !finite(&to) {
            return Err("formation: path_to_m must be finite".into());
        }
    }
    if !(speed_m_s.is_finite() && speed_m_s > 0.0) {
        return Err("formation: speed_m_s must be > 0".into());
    }
    Ok(())
}

fn finite(xs: &[f64]) -> bool {
    xs.iter().all(|x| x.is_finite())
}

fn positive(name: &str, x: f64) -> Result<(), String> {
    if x.is_finite() && x > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be > 0, got {x}"))
    }
}

/// Period, laps and ramp of a circle or figure eight.
fn periodic(period_s: f64, laps: f64, ramp_s: f64) -> Result<(), String> {
    positive("period_s", period_s)?;
    positive("laps", laps)?;
    positive("ramp_s", ramp_s)
}

fn fly_waypoints(
    waypoints: &[CommandWaypoint],
    v_max_m_s: f64,
    a_max_m_s2: f64,
    max_thrust_fraction: Option<f64>,
) -> Result<(), String> {
    if waypoints.is_empty() || waypoints.len() > MAX_WAYPOINTS {
        return Err(format!(
            "fly_waypoints: 1..={MAX_WAYPOINTS} waypoints, got {}",
            waypoints.len()
        ));
    }
    if !waypoints
        .iter()
        .all(|w| finite(&w.p_m) && w.yaw_rad.is_none_or(f64::is_finite))
    {
        return Err("fly_waypoints: waypoints must be finite".into());
    }
    positive("v_max_m_s", v_max_m_s)?;
    positive("a_max_m_s2", a_max_m_s2)?;
    match max_thrust_fraction {
        Some(f) if !(f > 0.0 && f <= 1.0) => {
            Err(format!("max_thrust_fraction must be in (0, 1], got {f}"))
        }
        _ => Ok(()),
    }
}

fn roll_pass(r: &RollPass) -> Result<(), String> {
    if !finite(&r.through_m) || !r.roll_rad.is_finite() {
        return Err("roll_pass: through_m and roll_rad must be finite".into());
    }
    positive("speed_m_s", r.speed_m_s)?;
    positive("rise_s", r.rise_s)?;
    positive("approach_s", r.approach_s)?;
    if r.hold_s.is_finite() && r.hold_s >= 0.0 {
        Ok(())
    } else {
        Err(format!("hold_s must be >= 0, got {}", r.hold_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_proto::operator::FormationShape;

    #[test]
    fn the_message_names_the_field() {
        let e = validate(&CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 0.0,
        })
        .unwrap_err();
        assert!(e.contains("duration_s must be > 0"), "{e}");
        let e = validate(&CommandKind::FlyWaypoints {
            waypoints: vec![],
            v_max_m_s: 1.0,
            a_max_m_s2: 1.0,
            max_thrust_fraction: None,
            refine_times: false,
        })
        .unwrap_err();
        assert!(e.contains("1..=1000 waypoints"), "{e}");
        let good = CommandKind::Formation {
            shape: FormationShape::Ellipse,
            scale_m: 1.0,
            center_m: [0.0, 0.0, 1.0],
            yaw_rad: 0.0,
            aspect: 0.5,
            corner: 0.0,
            leaders: vec![],
            path_to_m: None,
            speed_m_s: 1.0,
        };
        validate(&good).unwrap();
        let mut bad = good.clone();
        if let CommandKind::Formation { speed_m_s, .. } = &mut bad {
            *speed_m_s = 0.0;
        }
        assert_eq!(
            validate(&bad).unwrap_err(),
            "formation: speed_m_s must be > 0"
        );
    }
}
