//! The mission layer of the multirotor: builds the [`Reference`] the vehicle
//! tracks next, and its [`Mode`], from one command (pure: no I/O, no clock;
//! the caller logs the outcome).
//!
//! Every kind is built here: the take-off, landing and go-to lines
//! ([`Trajectory::line`]), the hold point, the periodic paths
//! ([`Periodic`]), the minimum-snap plan through waypoints and the roll pass
//! (both returned as a [`PlanJob`], an owned request that the caller runs
//! off the control loop: the plan starts at [`ReferenceContext::plan_at_s`],
//! a fixed planning latency ahead, from the reference state at that time),
//! and the formation slot (the formation behaviour itself is started by the
//! caller's `start_formation`).

use crate::onboard::{Mode, LAND_TARGET_BELOW_GROUND_M};
use nalgebra::Vector3;
use swarm_core::vehicle::MultirotorParams;
use swarm_multirotor::planning::fly::{plan_from_reference, FlyError, FlyOptions};
use swarm_multirotor::planning::roll_pass::{plan_roll_pass, RollPassError};
use swarm_multirotor::reference::{Periodic, Reference};
use swarm_proto::operator::{CommandKind, CommandWaypoint, RollPass};
use swarm_proto::trajectory::{FlatOutputs, Trajectory};

/// What a command is built against: the vehicle at the time it is applied.
pub struct ReferenceContext<'a> {
    /// Simulation time, s.
    pub t_s: f64,
    /// Start time of a plan asked for now, s (`t_s` plus the planning
    /// latency): the plan starts there from the reference state at that
    /// time, which the vehicle keeps flying until then.
    pub plan_at_s: f64,
    /// Where the vehicle is asked to be now: the current reference point
    /// (position m, yaw rad), or the estimate when there is none.
    pub anchor: (Vector3<f64>, f64),
    /// The estimated position (m) and yaw (rad), or the start pose.
    pub here: (Vector3<f64>, f64),
    /// The reference flown now.
    pub current: &'a Reference,
    pub mode: Mode,
}

/// What a command builds: a reference to fly now, or a plan to compute
/// off the control loop (flown once it is done, from its start time).
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    Now(Built),
    Plan(PlanJob),
}

/// A built reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Built {
    pub reference: Reference,
    pub mode: Mode,
    /// The rotors are stopped (a take-off from the ground): the motor model
    /// restarts from rest.
    pub motors_from_rest: bool,
    /// What a planner reported, for the log.
    pub planned: Option<Planned>,
}

/// A successful plan's figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Planned {
    Waypoints {
        segments: usize,
        duration_s: f64,
        snap_cost: f64,
        max_rotor_speed_rad_s: f64,
    },
    RollPass {
        entry_s: f64,
        entry_p_m: Vector3<f64>,
        entry_v_m_s: Vector3<f64>,
    },
}

/// Why a command built no reference (the current one is kept).
#[derive(Debug, Clone, PartialEq)]
pub enum NotBuilt {
    /// A take-off while airborne (not counted as rejected).
    AlreadyAirborne,
    /// A landing on the ground: nothing to do (not counted).
    OnTheGround,
    /// Any other command while landed.
    Landed,
    Waypoints(FlyError),
    Formation(String),
    /// A roll pass starts from hover only; the mode it came in.
    RollPassNeedsHover(Mode),
    RollPass(RollPassError),
}

impl NotBuilt {
    /// Whether the command counts as rejected.
    pub fn is_rejection(&self) -> bool {
        !matches!(self, NotBuilt::AlreadyAirborne | NotBuilt::OnTheGround)
    }
}

/// A planning request, owned (it borrows nothing of the vehicle), so that
/// it can be run off the control loop.
#[derive(Debug, Clone, PartialEq)]
pub enum PlanJob {
    /// Minimum snap through `waypoints` from the reference state `start`
    /// with its derivatives ([`plan_from_reference`]).
    Waypoints {
        start: FlatOutputs,
        t0_s: f64,
        waypoints: Vec<CommandWaypoint>,
        opts: FlyOptions,
    },
    /// A roll pass from the hover point `p0_m`, `yaw0_rad` at rest
    /// ([`plan_roll_pass`]).
    RollPass {
        p0_m: Vector3<f64>,
        yaw0_rad: f64,
        t0_s: f64,
        cmd: RollPass,
    },
}

impl PlanJob {
    /// The command's name, for the log.
    pub fn name(&self) -> &'static str {
        match self {
            PlanJob::Waypoints { .. } => "fly_waypoints",
            PlanJob::RollPass { .. } => "roll_pass",
        }
    }

    /// Start time of the plan, s.
    pub fn t0_s(&self) -> f64 {
        match self {
            PlanJob::Waypoints { t0_s, .. } | PlanJob::RollPass { t0_s, .. } => *t0_s,
        }
    }

    /// Plan: the reference to fly in [`Mode::Track`], or why not.
    pub fn run(&self, params: &MultirotorParams) -> Result<Built, NotBuilt> {
        let (reference, planned) = match self {
            PlanJob::Waypoints {
                start,
                t0_s,
                waypoints,
                opts,
            } => {
                let (plan, check) = plan_from_reference(start, *t0_s, waypoints, opts, params)
                    .map_err(NotBuilt::Waypoints)?;
                let planned = Planned::Waypoints {
                    segments: plan.trajectory.segments.len(),
                    duration_s: plan.trajectory.duration(),
                    snap_cost: plan.cost.snap,
                    max_rotor_speed_rad_s: check.max_rotor_speed_rad_s,
                };
                (Reference::Trajectory(plan.trajectory), planned)
            }
            PlanJob::RollPass {
                p0_m,
                yaw0_rad,
                t0_s,
                cmd,
            } => {
                let plan = plan_roll_pass(*p0_m, *yaw0_rad, *t0_s, cmd, params)
                    .map_err(NotBuilt::RollPass)?;
                let planned = Planned::RollPass {
                    entry_s: plan.attitude.t0_s,
                    entry_p_m: plan.attitude.entry_p,
                    entry_v_m_s: plan.attitude.entry_v,
                };
                let reference = Reference::RollPass {
                    plan,
                    rolling: false,
                };
                (reference, planned)
            }
        };
        Ok(Built {
            planned: Some(planned),
            ..fly(reference, Mode::Track)
        })
    }
}

/// `reference` in `mode`, nothing planned.
fn fly(reference: Reference, mode: Mode) -> Built {
    Built {
        reference,
        mode,
        motors_from_rest: false,
        planned: None,
    }
}

/// The reference and mode `cmd` asks for in `ctx`. A formation command is
/// handed to `start_formation` (which starts the behaviour that gives the
/// slot each tick, or says why it cannot).
pub fn build(
    cmd: CommandKind,
    ctx: &ReferenceContext,
    start_formation: impl FnOnce(&CommandKind) -> Result<(), String>,
) -> Result<Step, NotBuilt> {
    let airborne = ctx.mode != Mode::Landed;
    let t = ctx.t_s;
    let (p0, yaw0) = ctx.anchor;
    let line = |from, to, yaw, duration_s| {
        Reference::Trajectory(Trajectory::line(t, from, to, yaw, duration_s))
    };
    Ok(Step::Now(match cmd {
        CommandKind::Takeoff {
            height_m,
            duration_s,
        } => {
            if airborne {
                return Err(NotBuilt::AlreadyAirborne);
            }
            let (p, yaw) = ctx.here;
            let target = p + Vector3::new(0.0, 0.0, height_m);
            Built {
                motors_from_rest: true,
                ..fly(line(p, target, yaw, duration_s), Mode::Takeoff)
            }
        }
        CommandKind::Land { duration_s } => {
            if !airborne {
                return Err(NotBuilt::OnTheGround);
            }
            let target = Vector3::new(p0.x, p0.y, -LAND_TARGET_BELOW_GROUND_M);
            fly(line(p0, target, yaw0, duration_s), Mode::Land)
        }
        _ if !airborne => return Err(NotBuilt::Landed),
        CommandKind::Hover => fly(Reference::Hold(FlatOutputs::hold(p0, yaw0)), Mode::Hover),
        CommandKind::GoTo { p, yaw, duration_s } => {
            fly(line(p0, p.into(), yaw, duration_s), Mode::Track)
        }
        CommandKind::FollowTrajectory { trajectory } => {
            fly(Reference::Trajectory(trajectory), Mode::Track)
        }
        CommandKind::Circle {
            center,
            radius_m,
            period_s,
            laps,
            ramp_s,
        } => {
            let c = Periodic::circle(t, center.into(), radius_m, period_s, laps, ramp_s);
            fly(Reference::Periodic(c), Mode::Track)
        }
        CommandKind::FigureEight {
            center,
            size_m,
            period_s,
            laps,
            ramp_s,
        } => {
            let f = Periodic::figure_eight(t, center.into(), size_m, period_s, laps, ramp_s);
            fly(Reference::Periodic(f), Mode::Track)
        }
        CommandKind::FlyWaypoints {
            waypoints,
            v_max_m_s,
            a_max_m_s2,
            max_thrust_fraction,
            refine_times,
        } => {
            // from the reference point at the plan's start with its
            // derivatives (the anchor at rest when there is none)
            let t0 = ctx.plan_at_s;
            let start = ctx
                .current
                .eval(t0)
                .unwrap_or_else(|| FlatOutputs::hold(p0, yaw0));
            let opts = FlyOptions {
                v_max_m_s,
                a_max_m_s2,
                max_thrust_fraction,
                refine_times,
            };
            return Ok(Step::Plan(PlanJob::Waypoints {
                start,
                t0_s: t0,
                waypoints,
                opts,
            }));
        }
        CommandKind::Formation { .. } => {
            // hold the anchor until the formation gives a slot
            start_formation(&cmd).map_err(NotBuilt::Formation)?;
            let hold = FlatOutputs::hold(p0, yaw0);
            fly(Reference::Formation { hold }, Mode::Formation)
        }
        CommandKind::RollPass(cmd) => {
            if ctx.mode != Mode::Hover {
                return Err(NotBuilt::RollPassNeedsHover(ctx.mode));
            }
            // the hold point is the reference until the plan's start
            return Ok(Step::Plan(PlanJob::RollPass {
                p0_m: p0,
                yaw0_rad: yaw0,
                t0_s: ctx.plan_at_s,
                cmd,
            }));
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::vehicle::VehicleSpec;

    fn crazyflie() -> MultirotorParams {
        VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
    }

    fn ctx(mode: Mode, current: &Reference) -> ReferenceContext<'_> {
        ReferenceContext {
            t_s: 3.0,
            plan_at_s: 3.25,
            anchor: (Vector3::new(0.0, 0.0, 1.0), 0.0),
            here: (Vector3::new(0.1, 0.0, 0.9), 0.2),
            current,
            mode,
        }
    }

    fn now(s: Step) -> Built {
        match s {
            Step::Now(b) => b,
            Step::Plan(job) => panic!("planned {job:?}"),
        }
    }

    /// A roll pass through (2, 0, 1) m at 2 m/s, rolled to 1.2 rad.
    fn roll_pass_through_2m() -> RollPass {
        RollPass {
            through_m: [2.0, 0.0, 1.0],
            speed_m_s: 2.0,
            roll_rad: 1.2,
            rise_s: 0.15,
            hold_s: 0.05,
            approach_s: 2.0,
        }
    }

    fn no_formation(_: &CommandKind) -> Result<(), String> {
        panic!("not a formation command")
    }

    #[test]
    fn a_take_off_starts_from_the_estimate_with_the_motors_from_rest() {
        let idle = Reference::Idle;
        let cmd = CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 2.0,
        };
        let b = now(build(cmd.clone(), &ctx(Mode::Landed, &idle), no_formation).unwrap());
        assert_eq!(
            (b.mode, b.motors_from_rest, b.planned),
            (Mode::Takeoff, true, None)
        );
        let start = b.reference.eval(3.0).unwrap();
        assert_eq!((start.p, start.yaw), (Vector3::new(0.1, 0.0, 0.9), 0.2));
        let hover = ctx(Mode::Hover, &idle);
        let e = build(cmd, &hover, no_formation).unwrap_err();
        assert!(e == NotBuilt::AlreadyAirborne && !e.is_rejection());
    }

    #[test]
    fn on_the_ground_only_a_take_off_builds_and_a_landing_is_not_a_rejection() {
        let idle = Reference::Idle;
        let landed = ctx(Mode::Landed, &idle);
        let e = build(CommandKind::Land { duration_s: 1.0 }, &landed, no_formation).unwrap_err();
        assert!(e == NotBuilt::OnTheGround && !e.is_rejection());
        let e = build(CommandKind::Hover, &landed, no_formation).unwrap_err();
        assert!(e == NotBuilt::Landed && e.is_rejection());
    }

    #[test]
    fn hover_holds_the_anchor_and_a_roll_pass_needs_hover() {
        let current = Reference::Hold(FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.0));
        let track = ctx(Mode::Track, &current);
        let b = now(build(CommandKind::Hover, &track, no_formation).unwrap());
        assert_eq!((b.reference, b.mode), (current.clone(), Mode::Hover));
        let pass = roll_pass_through_2m();
        let e = build(CommandKind::RollPass(pass), &track, no_formation).unwrap_err();
        assert_eq!(e, NotBuilt::RollPassNeedsHover(Mode::Track));
    }

    #[test]
    fn a_plan_starts_at_the_latency_from_the_reference_state_there() {
        // a line from (0,0,1) to (2,0,1) over 2 s from t = 2: at 3.25 s the
        // reference is moving, and the plan must start from that state
        let line = Reference::Trajectory(Trajectory::line(
            2.0,
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(2.0, 0.0, 1.0),
            0.0,
            2.0,
        ));
        let c = ctx(Mode::Track, &line);
        let cmd = CommandKind::FlyWaypoints {
            waypoints: vec![CommandWaypoint {
                p_m: [2.0, 2.0, 1.0],
                yaw_rad: None,
            }],
            v_max_m_s: 2.5,
            a_max_m_s2: 3.0,
            max_thrust_fraction: None,
            refine_times: false,
        };
        let Step::Plan(job) = build(cmd, &c, no_formation).unwrap() else {
            panic!("fly_waypoints is planned off the loop");
        };
        assert_eq!((job.name(), job.t0_s()), ("fly_waypoints", 3.25));
        let PlanJob::Waypoints { start, .. } = &job else {
            panic!("a waypoint job")
        };
        assert_eq!(*start, line.eval(3.25).unwrap());
        assert!(start.v.x > 0.1, "the line is moving at the plan's start");
        // the plan flown from there is continuous with the line at t0
        let built = job.run(&crazyflie()).unwrap();
        let f = built.reference.eval(3.25).unwrap();
        let g = line.eval(3.25).unwrap();
        for (a, b) in [(f.p, g.p), (f.v, g.v), (f.a, g.a), (f.j, g.j)] {
            assert!((a - b).norm() < 1e-9, "{a} vs {b}");
        }
        assert_eq!(built.mode, Mode::Track);
        // a roll pass from hover starts at the latency too
        let hold = Reference::Hold(FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.0));
        let pass = roll_pass_through_2m();
        let Step::Plan(job) = build(
            CommandKind::RollPass(pass),
            &ctx(Mode::Hover, &hold),
            no_formation,
        )
        .unwrap() else {
            panic!("roll_pass is planned off the loop");
        };
        assert_eq!((job.name(), job.t0_s()), ("roll_pass", 3.25));
    }
}
