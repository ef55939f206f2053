//! Wheel-speed PI control with back-EMF compensation, anti-windup and
//! limiters (report §3, fig. 3), run at 1 kHz per wheel.
//!
//! # Plant seen by the controller
//! Wheel side (see the plant's `dc_motor` docs; inductance neglected since
//! `L/R` = 0.11 ms ≪ 1 ms):
//!
//! ```text
//! J ω̇ = (ρ η k_t / R_a) (u − k_e ρ ω) − ρ² η K_v ω − (Coulomb)
//! J   = J_m ρ² η + M R²/2            (report eq. 4 × ρ²η, straight motion)
//! ```
//!
//! The controller adds the back-EMF estimate to its output,
//! `u = u_PI + k̂_e ρ ω_meas`, which cancels the `−k_e ρ ω` term, leaving
//! (with `b₀ = ρ η k_t /(R_a J)`, `a = ρ² η K_v / J ≈ 0.08 s⁻¹`)
//! `ω̇ = b₀ u_PI − a ω`: a first-order (almost pure-integrator) plant.
//!
//! # Pole placement
//! With `u_PI = K_p (β ω_ref − ω) + K_i ∫(ω_ref − ω)` the closed loop has the
//! characteristic polynomial `s² + (a + b₀ K_p) s + b₀ K_i`; matching it to
//! `s² + 2ζω_n s + ω_n²` gives
//!
//! ```text
//! K_p = (2ζω_n − a)/b₀,    K_i = ω_n²/b₀
//! ```
//!
//! The reference-to-speed transfer is `(β b₀K_p s + b₀K_i)/(s² + 2ζω_n s + ω_n²)`;
//! with `ζ = 1` and setpoint weight `β = ω_n/(2ω_n − a) ≈ ½` its zero cancels one
//! pole and the step response is first order, `1 − e^{−ω_n t}` (no
//! overshoot; with `β = 1` the zero at `ω_n/2` gives 13.5 %). For the shipped
//! motor `b₀ ≈ 76.7 rad s⁻²/V`; `ω_n = 60 rad/s` (ten times below the 1 kHz
//! Nyquist rate, 2.4 × faster than the open-loop 29 ms) gives
//! `K_p ≈ 1.563 V/(rad/s)`, `K_i ≈ 46.9 V/rad`.
//!
//! The report's gains `K_p = 1.535`, `K_i = 1.033` (tuned in Simulink for
//! the minibot at 1 ms) are the starting point: read in the same units for
//! our motor, `K_p` gives `b₀K_p ≈ 118 s⁻¹`, about our `2ω_n`, but
//! `K_i = 1.033` puts the integral pole at `K_i/K_p ≈ 0.7 rad/s`: the
//! steady-state error then decays over seconds. Pole placement keeps the
//! proportional gain and raises `K_i` ≈ 45 × ([`WheelPiGains::report`]
//! keeps the originals for comparison).
//!
//! # Anti-windup and limiters
//! Conditional integration (clamping): the integral is frozen whenever the
//! voltage saturates and the error would drive it further into saturation;
//! while saturated it is also bled by back-calculation
//! (`İ = (u_sat − u_unsat)/T_t`, `T_t = T_i/3`) so that a long saturation
//! (wheel blocked against a wall) leaves the integral where the limit is,
//! not where it was. It is bounded by `U_max + K_p (1 − β) ω_max`, the most a
//! feasible steady state needs. The two limiters of the report are the
//! reference limiter (`|ω_ref| ≤ ω_max`, and a slew limit on `ω_ref`) and
//! the voltage limiter (`|u| ≤ U_max`).

use swarm_core::diff_drive::DiffDriveParams;

/// Controller constants; every field in SI with units in the name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelPiGains {
    pub kp_v_per_rad_s: f64,
    pub ki_v_per_rad: f64,
    /// Setpoint weight `β` of the proportional term (1 = plain PI).
    pub setpoint_weight: f64,
    /// Back-EMF compensation `k̂_e ρ`, V/(rad/s) of the wheel (0 disables it).
    pub back_emf_v_per_rad_s: f64,
    pub voltage_limit_v: f64,
    /// Reference limiter, rad/s of the wheel.
    pub speed_limit_rad_s: f64,
    /// Reference slew limiter, rad/s² (infinite disables it).
    pub accel_limit_rad_s2: f64,
    /// Anti-windup on/off (off only to demonstrate windup in tests).
    pub anti_windup: bool,
    /// Back-calculation tracking time constant `T_t`, s (0 = conditional
    /// integration only).
    pub tracking_time_s: f64,
}

impl WheelPiGains {
    /// `b₀ = ρ η k_t /(R_a J)` and `a = ρ²η K_v / J` of the compensated plant.
    pub fn plant_b0_a(p: &DiffDriveParams) -> (f64, f64) {
        let j = p.wheel_inertia_translation_kg_m2();
        (
            p.wheel_torque_constant_nm_per_a() / (p.motor_resistance_ohm * j),
            p.wheel_viscous_friction_nm_s_per_rad() / j,
        )
    }

    /// Pole placement (module docs) for natural frequency `omega_n_rad_s`
    /// and damping `zeta`, with the zero-cancelling setpoint weight.
    pub fn pole_placement(p: &DiffDriveParams, omega_n_rad_s: f64, zeta: f64) -> Self {
        let (b0, a) = Self::plant_b0_a(p);
        let kp = (2.0 * zeta * omega_n_rad_s - a) / b0;
        let ki = omega_n_rad_s * omega_n_rad_s / b0;
        // Zero at −K_i/(β K_p) placed on the pole −ω_n (exact for ζ = 1).
        let beta = (ki / (kp * omega_n_rad_s)).clamp(0.0, 1.0);
        Self {
            kp_v_per_rad_s: kp,
            ki_v_per_rad: ki,
            setpoint_weight: beta,
            back_emf_v_per_rad_s: p.wheel_back_emf_v_per_rad_s(),
            voltage_limit_v: p.voltage_limit_v,
            speed_limit_rad_s: 0.9 * p.max_wheel_speed_rad_s(),
            accel_limit_rad_s2: f64::INFINITY,
            anti_windup: true,
            // A third of the integral time K_p/K_i (≈ 33 ms).
            tracking_time_s: kp / ki / 3.0,
        }
    }

    /// The design used on the robot: `ω_n = 60 rad/s`, `ζ = 1`.
    pub fn for_robot(p: &DiffDriveParams) -> Self {
        Self::pole_placement(p, 60.0, 1.0)
    }

    /// The report's gains (eqs. 5–6), same limiters.
    pub fn report(p: &DiffDriveParams) -> Self {
        Self {
            kp_v_per_rad_s: 1.535,
            ki_v_per_rad: 1.033,
            setpoint_weight: 1.0,
            ..Self::for_robot(p)
        }
    }
}

/// One wheel's controller.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelPi {
    pub gains: WheelPiGains,
    integral_v: f64,
    reference_rad_s: f64,
    saturated: bool,
}

impl WheelPi {
    pub fn new(gains: WheelPiGains) -> Self {
        Self {
            gains,
            integral_v: 0.0,
            reference_rad_s: 0.0,
            saturated: false,
        }
    }

    /// Forget the integral and the limited reference.
    pub fn reset(&mut self) {
        self.integral_v = 0.0;
        self.reference_rad_s = 0.0;
    }

    /// The reference after the limiters, rad/s.
    pub fn limited_reference(&self) -> f64 {
        self.reference_rad_s
    }

    /// Whether the last output hit the voltage limit.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// One control period: wheel speed reference and measurement (rad/s),
    /// returns the motor voltage (V), within `±voltage_limit_v`.
    pub fn step(&mut self, reference_rad_s: f64, measured_rad_s: f64, dt: f64) -> f64 {
        let g = self.gains;
        let r_in = if reference_rad_s.is_finite() {
            reference_rad_s.clamp(-g.speed_limit_rad_s, g.speed_limit_rad_s)
        } else {
            0.0
        };
        let y = if measured_rad_s.is_finite() {
            measured_rad_s
        } else {
            0.0
        };
        let max_dr = g.accel_limit_rad_s2 * dt;
        self.reference_rad_s += (r_in - self.reference_rad_s).clamp(-max_dr, max_dr);
        let r = self.reference_rad_s;
        let e = r - y;
        let u_ff = g.back_emf_v_per_rad_s * y;
        let u_p = g.kp_v_per_rad_s * (g.setpoint_weight * r - y);
        let candidate_i = self.integral_v + g.ki_v_per_rad * e * dt;
        let u_unsat = u_ff + u_p + candidate_i;
        let u = u_unsat.clamp(-g.voltage_limit_v, g.voltage_limit_v);
        self.saturated = u != u_unsat;
        if !g.anti_windup {
            self.integral_v = candidate_i;
            return u;
        }
        // Conditional integration: no integration that pushes further into
        // saturation...
        let winding_up = self.saturated && (u_unsat - u) * e > 0.0;
        if !winding_up {
            self.integral_v = candidate_i;
        }
        // ... plus back-calculation: while saturated, bleed the integral so
        // the unsaturated output tracks the limit (time constant T_t).
        if self.saturated && g.tracking_time_s > 0.0 {
            let excess = u_ff + u_p + self.integral_v - u;
            let bled = self.integral_v - excess * (dt / g.tracking_time_s).min(1.0);
            // Only unwind what was accumulated: never cross zero against the error.
            self.integral_v = if e > 0.0 {
                bled.max(self.integral_v.min(0.0))
            } else {
                bled.min(self.integral_v.max(0.0))
            };
        }
        // Bound: the largest integral a feasible steady state needs (the
        // setpoint weight makes the P term −K_p(1−β)ω_ref at rest on the
        // reference, which the integral must cancel).
        let bound = g.voltage_limit_v
            + g.kp_v_per_rad_s * (1.0 - g.setpoint_weight).abs() * g.speed_limit_rad_s;
        self.integral_v = self.integral_v.clamp(-bound, bound);
        u
    }
}

/// Wheel speed from successive encoder counts: `Δticks · 2π/N / dt`.
#[derive(Debug, Clone, PartialEq)]
pub struct TickSpeed {
    pub rad_per_tick: f64,
    last: Option<i64>,
}

impl TickSpeed {
    pub fn new(ticks_per_rev: u32) -> Self {
        Self {
            rad_per_tick: std::f64::consts::TAU / f64::from(ticks_per_rev.max(1)),
            last: None,
        }
    }

    pub fn update(&mut self, ticks: i64, dt: f64) -> f64 {
        let w = match self.last {
            Some(prev) if dt > 0.0 => ticks.wrapping_sub(prev) as f64 * self.rad_per_tick / dt,
            _ => 0.0,
        };
        self.last = Some(ticks);
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::vehicle::VehicleSpec;

    fn eurobot() -> DiffDriveParams {
        VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
    }

    /// The compensated plant `ω̇ = b₀ u_PI − a ω` closed with the discrete
    /// PI: the characteristic roots must be the placed ones.
    #[test]
    fn pole_placement_puts_the_poles_where_asked() {
        let p = eurobot();
        let g = WheelPiGains::pole_placement(&p, 60.0, 1.0);
        let (b0, a) = WheelPiGains::plant_b0_a(&p);
        assert!((a + b0 * g.kp_v_per_rad_s - 120.0).abs() < 1e-9);
        assert!((b0 * g.ki_v_per_rad - 3600.0).abs() < 1e-9);
        assert!(g.setpoint_weight > 0.45 && g.setpoint_weight < 0.55);
        assert!(
            (g.kp_v_per_rad_s - 1.535).abs() < 0.1,
            "{}",
            g.kp_v_per_rad_s
        );
    }

    #[test]
    fn integral_freezes_while_saturated_against_the_error() {
        let p = eurobot();
        let mut c = WheelPi::new(WheelPiGains::for_robot(&p));
        for _ in 0..1000 {
            let u = c.step(40.0, 0.0, 1e-3);
            assert_eq!(u, p.voltage_limit_v);
        }
        assert!(c.integral_v.abs() < 1.0, "integral {}", c.integral_v);
        let mut naive = WheelPi::new(WheelPiGains {
            anti_windup: false,
            ..WheelPiGains::for_robot(&p)
        });
        for _ in 0..1000 {
            naive.step(40.0, 0.0, 1e-3);
        }
        assert!(naive.integral_v > 100.0);
    }

    #[test]
    fn limiters_bound_the_reference_and_the_voltage() {
        let p = eurobot();
        let mut g = WheelPiGains::for_robot(&p);
        g.accel_limit_rad_s2 = 100.0;
        let mut c = WheelPi::new(g);
        c.step(1e9, 0.0, 1e-3);
        assert!((c.limited_reference() - 0.1).abs() < 1e-12);
        for _ in 0..10_000 {
            let u = c.step(1e9, 0.0, 1e-3);
            assert!(u.abs() <= p.voltage_limit_v);
        }
        assert!((c.limited_reference() - g.speed_limit_rad_s).abs() < 1e-9);
        assert!(c.step(f64::NAN, f64::NAN, 1e-3).is_finite());
    }

    #[test]
    fn tick_speed() {
        let mut s = TickSpeed::new(38000);
        assert_eq!(s.update(5, 1e-3), 0.0);
        let w = s.update(5 + 38, 1e-3);
        assert!((w - 38.0 * std::f64::consts::TAU / 38000.0 / 1e-3).abs() < 1e-9);
    }
}
