//! The game strategy as an explicit finite-state machine (report §7.2,
//! fig. 12): calibrate in the base, leave it, collect targets (up to the
//! carrying capacity), return to the base, deposit, repeat; avoid the
//! opponent by falling back to the last node, dropping the current target
//! and re-planning to the next one (report §6.3); go home in time for the
//! end of the match.
//!
//! | state        | `mode`       | leaves when                                   |
//! |--------------|--------------|-----------------------------------------------|
//! | Calibrate    | `calibrate`  | both walls bumped → LeaveBase                 |
//! | LeaveBase    | `leave_base` | exit node reached → Collect / Return / Patrol |
//! | Collect      | `collect`    | target reached and grabbed → next decision    |
//! | Return       | `return`     | base node reached → Deposit                   |
//! | Deposit      | `deposit`    | deposit time elapsed → LeaveBase or End       |
//! | Avoid        | `avoid`      | back on the last node → re-plan               |
//! | Patrol       | `patrol`     | nothing left to collect: tour the nodes       |
//! | End          | `end`        | (final) match over, or home with no time left |
//!
//! Every moving state checks each step whether the opponent blocks the next
//! leg (within `lookahead_m`, closer than the sum of the radii plus margin)
//! and whether there is still time to get home; the robot also stops dead
//! when the opponent is closer than `stop_distance_m` ahead.

use std::f64::consts::PI;
use std::ops::ControlFlow;

use swarm_core::geometry::Pose2;
use swarm_core::so3::wrap_pi;

use super::astar::NodeGraph;
use super::calibration::{Calibration, CalibrationConfig};
use super::dist;
use super::field::{point_segment_distance, Field};
use super::navigation::{NavConfig, Navigator};
use super::total::predicted_bearing;

/// The states of the game.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Calibrate,
    LeaveBase,
    Collect,
    Return,
    Deposit,
    Avoid,
    Patrol,
    End,
}

impl Mode {
    /// Short lowercase name, published as the agent's `mode`.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Calibrate => "calibrate",
            Mode::LeaveBase => "leave_base",
            Mode::Collect => "collect",
            Mode::Return => "return",
            Mode::Deposit => "deposit",
            Mode::Avoid => "avoid",
            Mode::Patrol => "patrol",
            Mode::End => "end",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct StrategyConfig {
    pub match_duration_s: f64,
    /// Keep this much time in hand when deciding to go home, s.
    pub return_margin_s: f64,
    pub capacity: usize,
    pub grab_time_s: f64,
    pub deposit_time_s: f64,
    /// Robot footprint radius (obstacle inflation, clearance), m.
    pub robot_radius_m: f64,
    pub opponent_radius_m: f64,
    /// Extra clearance to the opponent when deciding the path is blocked, m.
    pub avoid_margin_m: f64,
    pub lookahead_m: f64,
    /// Stop dead when the opponent is this close ahead (centre to centre), m.
    pub stop_distance_m: f64,
    /// Average speed used to estimate travel times, m/s.
    pub planning_speed_m_s: f64,
    /// Tour the nodes when no target is left (keeps the robot moving).
    pub patrol: bool,
    /// Cruise speed, m/s.
    pub cruise_m_s: f64,
    /// Arrival radius at intermediate nodes, m.
    pub waypoint_radius_m: f64,
}

impl StrategyConfig {
    pub fn new(robot_radius_m: f64) -> Self {
        Self {
            match_duration_s: 100.0,
            return_margin_s: 6.0,
            capacity: 2,
            grab_time_s: 0.4,
            deposit_time_s: 1.0,
            robot_radius_m,
            opponent_radius_m: 0.15,
            avoid_margin_m: 0.12,
            lookahead_m: 0.8,
            stop_distance_m: robot_radius_m + 0.15 + 0.08,
            planning_speed_m_s: 0.25,
            patrol: false,
            cruise_m_s: 0.5,
            waypoint_radius_m: 0.04,
        }
    }
}

/// What the strategy needs each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrategyInput {
    pub time_s: f64,
    /// Best pose estimate (odometry during calibration, EKF after).
    pub pose: Pose2,
    /// Measured wheel speeds (left, right), rad/s.
    pub wheel_speed_rad_s: [f64; 2],
    /// Tracked opponent position, if any.
    pub opponent_m: Option<[f64; 2]>,
}

/// What the strategy commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrategyOutput {
    pub wheel_ref_rad_s: [f64; 2],
    /// Calibration result to apply to the odometry now.
    pub pose_reset: Option<Pose2>,
    /// Calibration just finished (start the EKF).
    pub calibrated: bool,
    pub mode: Mode,
}

/// Bookkeeping per target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetStatus {
    Open,
    /// Dropped because of the opponent; retried when nothing else is open.
    Dropped,
    Carried,
    Deposited,
}

/// The game FSM.
#[derive(Debug, Clone)]
pub struct Strategy {
    pub config: StrategyConfig,
    pub graph: NodeGraph,
    base_node: usize,
    exit_node: usize,
    first_target_node: usize,
    pub targets: Vec<TargetStatus>,
    mode: Mode,
    mode_since_s: f64,
    nav: Navigator,
    calibration: Calibration,
    route: Vec<usize>,
    route_pos: usize,
    last_node: usize,
    goal_target: Option<usize>,
    /// Where Avoid goes back to, and what to do after.
    resume: Mode,
    patrol_pos: usize,
    grab_started: Option<f64>,
    /// Number of avoidance manoeuvres.
    pub avoid_count: u32,
    /// Time stamps of mode changes (for logs).
    pub transitions: Vec<(f64, &'static str)>,
}

impl Strategy {
    pub fn new(
        field: &Field,
        config: StrategyConfig,
        nav: NavConfig,
        calibration: CalibrationConfig,
    ) -> Self {
        let mut nodes = field.waypoints_m.clone();
        let first_target_node = nodes.len();
        nodes.extend(field.targets_m.iter().copied());
        let graph = NodeGraph::build(nodes, field, config.robot_radius_m, 1.6);
        let mut nav = Navigator::new(nav);
        nav.config.v_max_m_s = config.cruise_m_s;
        Self {
            targets: vec![TargetStatus::Open; field.targets_m.len()],
            config,
            graph,
            base_node: 0,
            exit_node: 1,
            first_target_node,
            mode: Mode::Calibrate,
            mode_since_s: 0.0,
            nav,
            calibration: Calibration::new(calibration),
            route: Vec::new(),
            route_pos: 0,
            last_node: 0,
            goal_target: None,
            resume: Mode::Collect,
            patrol_pos: 0,
            grab_started: None,
            avoid_count: 0,
            transitions: vec![(0.0, "calibrate")],
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn carried(&self) -> usize {
        self.targets
            .iter()
            .filter(|t| **t == TargetStatus::Carried)
            .count()
    }

    pub fn deposited(&self) -> usize {
        self.targets
            .iter()
            .filter(|t| **t == TargetStatus::Deposited)
            .count()
    }

    fn set_mode(&mut self, m: Mode, t: f64) {
        if m != self.mode {
            self.mode = m;
            self.mode_since_s = t;
            self.transitions.push((t, m.name()));
            self.nav.reset();
        }
    }

    fn blocked_by(&self, opp: Option<[f64; 2]>) -> impl Fn(usize, usize) -> bool + '_ {
        let clearance =
            self.config.robot_radius_m + self.config.opponent_radius_m + self.config.avoid_margin_m;
        move |a, b| {
            opp.is_some_and(|o| {
                point_segment_distance(o, self.graph.nodes_m[a], self.graph.nodes_m[b]) < clearance
            })
        }
    }

    fn travel_time(&self, len_m: f64, nodes: usize) -> f64 {
        len_m / self.config.planning_speed_m_s + 1.0 * nodes as f64
    }

    /// Time to get from `from` to the base node (ignoring the opponent).
    fn time_home(&self, from: usize) -> f64 {
        self.graph
            .plan(from, self.base_node, |_, _| false)
            .map(|(p, l)| self.travel_time(l, p.len()))
            .unwrap_or(f64::INFINITY)
    }

    fn set_route(&mut self, path: Vec<usize>) {
        // The path starts at the node we stand on.
        self.route = path;
        self.route_pos = if self.route.len() > 1 { 1 } else { 0 };
        self.nav.reset();
    }

    /// Choose what to do next from `last_node`.
    fn decide(&mut self, t: f64, opp: Option<[f64; 2]>) {
        let end = self.config.match_duration_s - self.config.return_margin_s;
        let carried = self.carried();
        if carried < self.config.capacity {
            let mut best: Option<(f64, usize, Vec<usize>)> = None;
            for pass in [TargetStatus::Open, TargetStatus::Dropped] {
                for (i, s) in self.targets.iter().enumerate() {
                    if *s != pass {
                        continue;
                    }
                    let node = self.first_target_node + i;
                    let Some((path, len)) =
                        self.graph.plan(self.last_node, node, self.blocked_by(opp))
                    else {
                        continue;
                    };
                    let eta = t
                        + self.travel_time(len, path.len())
                        + self.config.grab_time_s
                        + self.time_home(node);
                    if eta > end {
                        continue;
                    }
                    if best.as_ref().is_none_or(|(l, _, _)| len < *l) {
                        best = Some((len, i, path));
                    }
                }
                if best.is_some() {
                    break;
                }
            }
            if let Some((_, i, path)) = best {
                self.goal_target = Some(i);
                self.set_route(path);
                self.set_mode(Mode::Collect, t);
                return;
            }
        }
        self.goal_target = None;
        let nothing_left = self
            .targets
            .iter()
            .all(|s| matches!(s, TargetStatus::Carried | TargetStatus::Deposited));
        if carried > 0
            || !self.config.patrol
            || t + self.time_home(self.last_node) + 10.0 > end
            || !nothing_left
        {
            self.go_home(t, opp);
        } else {
            self.set_mode(Mode::Patrol, t);
            self.next_patrol_leg(opp);
        }
    }

    fn go_home(&mut self, t: f64, opp: Option<[f64; 2]>) {
        if self.last_node == self.base_node {
            self.route = vec![self.base_node];
            self.route_pos = 0;
            self.set_mode(Mode::Return, t);
            return;
        }
        let path = self
            .graph
            .plan(self.last_node, self.base_node, self.blocked_by(opp))
            .or_else(|| {
                self.graph
                    .plan(self.last_node, self.base_node, |_, _| false)
            })
            .map(|(p, _)| p)
            .unwrap_or_else(|| vec![self.last_node, self.base_node]);
        self.set_route(path);
        self.set_mode(Mode::Return, t);
    }

    fn next_patrol_leg(&mut self, opp: Option<[f64; 2]>) {
        let n = self.first_target_node;
        for _ in 0..n {
            self.patrol_pos = (self.patrol_pos + 1) % n;
            let goal = self.patrol_pos.max(1);
            if goal == self.last_node {
                continue;
            }
            if let Some((p, _)) = self.graph.plan(self.last_node, goal, self.blocked_by(opp)) {
                self.set_route(p);
                return;
            }
        }
        self.route = vec![self.last_node];
        self.route_pos = 0;
    }

    fn stop(mode: Mode) -> StrategyOutput {
        StrategyOutput {
            wheel_ref_rad_s: [0.0; 2],
            pose_reset: None,
            calibrated: false,
            mode,
        }
    }

    /// One step of the FSM (call at the control rate).
    pub fn step(&mut self, inp: StrategyInput, dt: f64) -> StrategyOutput {
        let t = inp.time_s;
        if t >= self.config.match_duration_s && self.mode != Mode::End {
            self.set_mode(Mode::End, t);
        }
        match self.mode {
            Mode::End => Self::stop(Mode::End),
            Mode::Calibrate => {
                let o = self
                    .calibration
                    .step(inp.pose, inp.wheel_speed_rad_s, &self.nav, dt);
                let mut out = StrategyOutput {
                    wheel_ref_rad_s: o.wheel_ref_rad_s,
                    pose_reset: o.pose_reset,
                    calibrated: false,
                    mode: Mode::Calibrate,
                };
                if o.done || o.failed {
                    out.calibrated = true;
                    self.last_node = self.base_node;
                    self.route = vec![self.base_node, self.exit_node];
                    self.route_pos = 1;
                    self.set_mode(Mode::LeaveBase, t);
                }
                out
            }
            Mode::Deposit => {
                if t - self.mode_since_s >= self.config.deposit_time_s {
                    for s in self.targets.iter_mut() {
                        if *s == TargetStatus::Carried {
                            *s = TargetStatus::Deposited;
                        }
                    }
                    for s in self.targets.iter_mut() {
                        if *s == TargetStatus::Dropped {
                            *s = TargetStatus::Open;
                        }
                    }
                    let end = self.config.match_duration_s - self.config.return_margin_s;
                    let open = self.targets.contains(&TargetStatus::Open);
                    if (open || self.config.patrol) && t + 15.0 < end {
                        self.route = vec![self.base_node, self.exit_node];
                        self.route_pos = 1;
                        self.set_mode(Mode::LeaveBase, t);
                    } else {
                        self.set_mode(Mode::End, t);
                    }
                }
                Self::stop(self.mode)
            }
            Mode::LeaveBase | Mode::Collect | Mode::Return | Mode::Avoid | Mode::Patrol => {
                self.follow(inp)
            }
        }
    }

    fn follow(&mut self, inp: StrategyInput) -> StrategyOutput {
        let t = inp.time_s;
        let pose = inp.pose;
        let Some(&next) = self.route.get(self.route_pos) else {
            self.decide(t, inp.opponent_m);
            return Self::stop(self.mode);
        };
        let next_xy = self.graph.nodes_m[next];
        let v_cap = match inp.opponent_m {
            Some(o) => match self.guard_leg(t, pose, next_xy, o) {
                ControlFlow::Continue(v_cap) => v_cap,
                ControlFlow::Break(out) => return out,
            },
            None => self.config.cruise_m_s,
        };
        if self.out_of_time(t, pose, next, next_xy, inp.opponent_m) {
            return Self::stop(self.mode);
        }
        let c = &self.config;
        let is_final = self.route_pos + 1 == self.route.len();
        let precise = is_final && (next >= self.first_target_node || next == self.base_node);
        self.nav.config.arrival_radius_m = if precise { 0.02 } else { c.waypoint_radius_m };
        let o = self.nav.step(pose, next_xy, v_cap);
        if !o.arrived {
            return StrategyOutput {
                wheel_ref_rad_s: o.wheel_ref_rad_s,
                pose_reset: None,
                calibrated: false,
                mode: self.mode,
            };
        }
        // Arrived on `next`.
        self.last_node = next;
        self.route_pos += 1;
        if self.route_pos < self.route.len() {
            return Self::stop(self.mode);
        }
        self.route_done(t, next, inp.opponent_m);
        Self::stop(self.mode)
    }

    /// The opponent at `o` against the leg to `next_xy`: the speed cap on
    /// the leg, or a stop (emergency, or the leg is blocked and the robot
    /// falls back to the last node, drops the target and re-plans).
    fn guard_leg(
        &mut self,
        t: f64,
        pose: Pose2,
        next_xy: [f64; 2],
        o: [f64; 2],
    ) -> ControlFlow<StrategyOutput, f64> {
        let c = &self.config;
        let clearance = c.robot_radius_m + c.opponent_radius_m + c.avoid_margin_m;
        // Emergency stop: opponent close and roughly where we are heading.
        let mut v_cap = c.cruise_m_s;
        let d = dist(o, pose.xy());
        let bearing = predicted_bearing(pose, o);
        let goal_dir = predicted_bearing(pose, next_xy);
        if d < c.stop_distance_m
            && bearing.abs() < 0.6 * PI
            && wrap_pi(goal_dir - bearing).abs() < 0.5 * PI
        {
            return ControlFlow::Break(Self::stop(self.mode));
        }
        if d < c.stop_distance_m + 0.3 {
            v_cap = 0.15;
        }
        // Blocked leg: fall back to the last node, drop the target, re-plan.
        if self.mode != Mode::Avoid
            && super::opponent::blocks_segment(o, pose.xy(), next_xy, clearance, c.lookahead_m)
        {
            self.avoid_count += 1;
            self.drop_goal_target();
            self.resume = if self.mode == Mode::Return {
                Mode::Return
            } else {
                Mode::Collect
            };
            let back = self.last_node;
            self.route = vec![back];
            self.route_pos = 0;
            self.set_mode(Mode::Avoid, t);
            return ControlFlow::Break(Self::stop(Mode::Avoid));
        }
        ControlFlow::Continue(v_cap)
    }

    /// Out of time: go home now (`true` if it did).
    fn out_of_time(
        &mut self,
        t: f64,
        pose: Pose2,
        next: usize,
        next_xy: [f64; 2],
        opponent_m: Option<[f64; 2]>,
    ) -> bool {
        if !matches!(self.mode, Mode::Collect | Mode::Patrol | Mode::LeaveBase) {
            return false;
        }
        let c = &self.config;
        let end = c.match_duration_s - c.return_margin_s;
        if t + self.time_home(next) + self.travel_time(dist(pose.xy(), next_xy), 1) > end {
            self.drop_goal_target();
            self.last_node = self.graph.nearest(pose.xy()).unwrap_or(self.last_node);
            self.go_home(t, opponent_m);
            return true;
        }
        false
    }

    /// Give up the current goal target: an open one becomes dropped.
    fn drop_goal_target(&mut self) {
        if let Some(i) = self.goal_target.take() {
            if self.targets[i] == TargetStatus::Open {
                self.targets[i] = TargetStatus::Dropped;
            }
        }
    }

    /// Arrived on `next`, the last node of the route: grab, deposit, resume
    /// or pick the next goal, by mode.
    fn route_done(&mut self, t: f64, next: usize, opponent_m: Option<[f64; 2]>) {
        match self.mode {
            Mode::Collect => {
                // Dwell on the target to grab it.
                if let Some(i) = self.goal_target {
                    self.route_pos -= 1; // stay here until grabbed
                    if self.grab_started.is_none() {
                        self.grab_started = Some(t);
                    }
                    if self
                        .grab_started
                        .is_some_and(|g| t - g >= self.config.grab_time_s)
                    {
                        self.grab_started = None;
                        self.targets[i] = TargetStatus::Carried;
                        self.goal_target = None;
                        self.route_pos += 1;
                        self.decide(t, opponent_m);
                    }
                } else {
                    self.decide(t, opponent_m);
                }
            }
            Mode::Return => {
                if next == self.base_node {
                    self.set_mode(Mode::Deposit, t);
                } else {
                    self.go_home(t, opponent_m);
                }
            }
            Mode::Avoid => {
                let resume = self.resume;
                if resume == Mode::Return {
                    self.go_home(t, opponent_m);
                } else {
                    self.decide(t, opponent_m);
                }
            }
            Mode::Patrol => {
                self.decide(t, opponent_m);
            }
            _ => self.decide(t, opponent_m),
        }
    }
}
