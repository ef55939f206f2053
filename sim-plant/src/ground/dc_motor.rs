//! Brushed DC motor with gearhead: the electromechanical model of report
//! §3 (eqs. 1–4), derived here rather than copied (the report as written mixes
//! the gear ratio and efficiency up).
//!
//! Electrical part (armature, voltage `u` saturated at `±U_max`):
//!
//! ```text
//! L di/dt = u − R i − k_e ω_m
//! ```
//!
//! Mechanical part, motor side (report eq. 2), with a load torque `τ_w` at
//! the wheel reflected through the gear (ratio `ρ = ω_m/ω_w`, efficiency
//! `η`):
//!
//! ```text
//! J_m ω̇_m = k_t i − K_v ω_m − C_f sgn(ω_m) − τ_w / (ρ η)
//! ```
//!
//! Multiplying by `ρ η` and using `ω_m = ρ ω_w` gives the wheel-side form
//! `J_m ρ² η ω̇_w = ρη (k_t i − K_v ρ ω_w − C_f sgn ω_w) − τ_w`; for one wheel
//! carrying half the robot in straight motion `τ_w = (M R²/2) ω̇_w`, which is
//! report eq. 4 multiplied by `ρ² η` (`J_m + M R²/(2ρ²η)` motor side).
//! The same efficiency is used when the load back-drives the motor (a
//! simplification: real gearheads are less efficient backwards).
//!
//! The current is advanced with the exact solution of the RL circuit with
//! the motor speed frozen over the step (`i∞ = (u − k_e ω_m)/R`, time
//! constant `L/R`), so the electrical time constant (0.11 ms for the shipped
//! motor) never makes the step unstable; with `L = 0` the current is
//! quasi-static.

use swarm_core::diff_drive::DiffDriveParams;

/// The motor and gearhead constants (a view of [`DiffDriveParams`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DcMotorParams {
    pub resistance_ohm: f64,
    pub inductance_h: f64,
    pub torque_constant_nm_per_a: f64,
    pub back_emf_v_s_per_rad: f64,
    pub rotor_inertia_kg_m2: f64,
    pub viscous_friction_nm_s_per_rad: f64,
    pub coulomb_friction_nm: f64,
    pub gear_ratio: f64,
    pub gear_efficiency: f64,
    pub voltage_limit_v: f64,
}

impl From<&DiffDriveParams> for DcMotorParams {
    fn from(p: &DiffDriveParams) -> Self {
        Self {
            resistance_ohm: p.motor_resistance_ohm,
            inductance_h: p.motor_inductance_h,
            torque_constant_nm_per_a: p.motor_torque_constant_nm_per_a,
            back_emf_v_s_per_rad: p.motor_back_emf_v_s_per_rad,
            rotor_inertia_kg_m2: p.motor_rotor_inertia_kg_m2,
            viscous_friction_nm_s_per_rad: p.motor_viscous_friction_nm_s_per_rad,
            coulomb_friction_nm: p.motor_coulomb_friction_nm,
            gear_ratio: p.gear_ratio,
            gear_efficiency: p.gear_efficiency,
            voltage_limit_v: p.voltage_limit_v,
        }
    }
}

impl DcMotorParams {
    /// Rotor inertia seen at the wheel, `J_m ρ² η`, kg·m².
    pub fn wheel_side_rotor_inertia(&self) -> f64 {
        self.rotor_inertia_kg_m2 * self.gear_ratio.powi(2) * self.gear_efficiency
    }

    /// Coulomb friction seen at the wheel, `ρ η C_f`, N·m.
    pub fn wheel_side_coulomb_nm(&self) -> f64 {
        self.gear_ratio * self.gear_efficiency * self.coulomb_friction_nm
    }
}

/// One motor's electrical state.
#[derive(Debug, Clone)]
pub struct DcMotor {
    pub params: DcMotorParams,
    current_a: f64,
    voltage_v: f64,
}

impl DcMotor {
    pub fn new(params: DcMotorParams) -> Self {
        Self {
            params,
            current_a: 0.0,
            voltage_v: 0.0,
        }
    }

    /// Armature current, A.
    pub fn current_a(&self) -> f64 {
        self.current_a
    }

    /// Voltage actually applied at the last step (after saturation), V.
    pub fn applied_voltage_v(&self) -> f64 {
        self.voltage_v
    }

    /// Advance the armature current by `dt` under the commanded voltage
    /// (saturated at `±voltage_limit_v`; NaN commands count as 0) with the
    /// wheel speed `wheel_speed_rad_s` frozen over the step.
    pub fn update_current(&mut self, voltage_cmd_v: f64, wheel_speed_rad_s: f64, dt: f64) {
        let p = &self.params;
        let u = if voltage_cmd_v.is_finite() {
            voltage_cmd_v.clamp(-p.voltage_limit_v, p.voltage_limit_v)
        } else {
            0.0
        };
        self.voltage_v = u;
        let omega_m = p.gear_ratio * wheel_speed_rad_s;
        let i_inf = (u - p.back_emf_v_s_per_rad * omega_m) / p.resistance_ohm;
        if p.inductance_h > 0.0 {
            let decay = (-p.resistance_ohm * dt / p.inductance_h).exp();
            self.current_a = i_inf + (self.current_a - i_inf) * decay;
        } else {
            self.current_a = i_inf;
        }
    }

    /// Smooth part of the torque delivered at the wheel (output shaft):
    /// `ρ η (k_t i − K_v ρ ω_w)`, N·m. Coulomb friction is applied by the
    /// integrator (it must not reverse the speed within a step).
    pub fn wheel_torque_nm(&self, wheel_speed_rad_s: f64) -> f64 {
        let p = &self.params;
        p.gear_ratio
            * p.gear_efficiency
            * (p.torque_constant_nm_per_a * self.current_a
                - p.viscous_friction_nm_s_per_rad * p.gear_ratio * wheel_speed_rad_s)
    }
}

/// Apply a Coulomb friction impulse `c·dt` against `speed` on a body of
/// inertia `inertia`, without reversing its sign (stiction at zero speed
/// when the drive torque is below the friction level is the caller's
/// `speed == 0` fixed point).
pub fn apply_coulomb(speed: f64, coulomb_nm: f64, inertia: f64, dt: f64) -> f64 {
    let dv = coulomb_nm * dt / inertia;
    if speed.abs() <= dv {
        0.0
    } else {
        speed - dv * speed.signum()
    }
}

/// A single motor driving a pure inertia through its gearhead: the wheel
/// of report eq. 4 (one wheel carrying half the robot in straight motion).
/// Used to test the wheel-speed controller in isolation.
#[derive(Debug, Clone)]
pub struct LoadedWheel {
    pub motor: DcMotor,
    /// Load inertia at the wheel, excluding the rotor (`M R²/2`), kg·m².
    pub load_inertia_kg_m2: f64,
    /// Wheel speed, rad/s.
    pub speed_rad_s: f64,
    /// Wheel angle, rad.
    pub angle_rad: f64,
    /// When set, the wheel is blocked (stall), e.g. pushed against a wall.
    pub locked: bool,
    /// External load torque at the wheel opposing positive rotation, N·m
    /// (e.g. pushing an object: force × wheel radius).
    pub load_torque_nm: f64,
    /// Integrator sub-steps per call (semi-implicit Euler).
    pub substeps: u32,
}

impl LoadedWheel {
    /// The wheel of `p` carrying half the robot mass.
    pub fn half_robot(p: &DiffDriveParams) -> Self {
        Self {
            motor: DcMotor::new(DcMotorParams::from(p)),
            load_inertia_kg_m2: 0.5 * p.mass_kg * p.wheel_radius_m.powi(2),
            speed_rad_s: 0.0,
            angle_rad: 0.0,
            locked: false,
            load_torque_nm: 0.0,
            substeps: 10,
        }
    }

    /// Total inertia at the wheel, kg·m².
    pub fn inertia(&self) -> f64 {
        self.load_inertia_kg_m2 + self.motor.params.wheel_side_rotor_inertia()
    }

    /// Advance by `dt` under `voltage_cmd_v` (semi-implicit Euler, `substeps`).
    pub fn step(&mut self, voltage_cmd_v: f64, dt: f64) {
        let n = self.substeps.max(1);
        let h = dt / f64::from(n);
        let j = self.inertia();
        for _ in 0..n {
            self.motor
                .update_current(voltage_cmd_v, self.speed_rad_s, h);
            if self.locked {
                self.speed_rad_s = 0.0;
                continue;
            }
            let tau = self.motor.wheel_torque_nm(self.speed_rad_s) - self.load_torque_nm;
            let w = self.speed_rad_s + h * tau / j;
            self.speed_rad_s = apply_coulomb(w, self.motor.params.wheel_side_coulomb_nm(), j, h);
            self.angle_rad += h * self.speed_rad_s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::vehicle::VehicleSpec;

    pub(crate) fn eurobot() -> DiffDriveParams {
        VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
    }

    #[test]
    fn steady_state_matches_the_torque_balance() {
        // At constant voltage the speed settles where k_t i = K_v ω_m + C_f,
        // i = (u − k_e ω_m)/R: solve for ω_m and compare.
        let p = eurobot();
        let mut w = LoadedWheel::half_robot(&p);
        for _ in 0..3000 {
            w.step(12.0, 1e-3);
        }
        let m = &w.motor.params;
        let kt = m.torque_constant_nm_per_a;
        let omega_m = (kt * 12.0 / m.resistance_ohm - m.coulomb_friction_nm)
            / (kt * m.back_emf_v_s_per_rad / m.resistance_ohm + m.viscous_friction_nm_s_per_rad);
        let expect = omega_m / m.gear_ratio;
        assert!(
            (w.speed_rad_s - expect).abs() < 1e-3 * expect,
            "{} vs {expect}",
            w.speed_rad_s
        );
    }

    #[test]
    fn time_constant_matches_j_r_over_k_squared() {
        let p = eurobot();
        let mut w = LoadedWheel::half_robot(&p);
        let m = w.motor.params;
        let k2 = m.gear_ratio.powi(2)
            * m.gear_efficiency
            * m.torque_constant_nm_per_a
            * m.back_emf_v_s_per_rad
            / m.resistance_ohm;
        let tau = w.inertia() / k2;
        let mut t = 0.0;
        let mut final_speed = 0.0;
        let mut t63 = None;
        let steps = (20.0 * tau / 1e-4) as usize;
        let mut trace = Vec::with_capacity(steps);
        for _ in 0..steps {
            w.step(10.0, 1e-4);
            t += 1e-4;
            trace.push((t, w.speed_rad_s));
            final_speed = w.speed_rad_s;
        }
        for (t, s) in trace {
            if t63.is_none() && s >= 0.632 * final_speed {
                t63 = Some(t);
            }
        }
        let t63 = t63.unwrap();
        assert!((t63 - tau).abs() < 0.05 * tau, "t63 {t63} vs tau {tau}");
    }

    #[test]
    fn voltage_saturates_and_locked_wheel_draws_stall_current() {
        let p = eurobot();
        let mut w = LoadedWheel::half_robot(&p);
        w.locked = true;
        w.step(100.0, 1e-2);
        assert_eq!(w.motor.applied_voltage_v(), p.voltage_limit_v);
        let stall = p.voltage_limit_v / p.motor_resistance_ohm;
        assert!((w.motor.current_a() - stall).abs() < 1e-6 * stall);
        assert_eq!(w.speed_rad_s, 0.0);
        w.step(f64::NAN, 1e-2);
        assert_eq!(w.motor.applied_voltage_v(), 0.0);
    }

    #[test]
    fn coulomb_friction_holds_below_breakaway_voltage() {
        let p = eurobot();
        let mut w = LoadedWheel::half_robot(&p);
        // Breakaway voltage R C_f / k_t ≈ 0.056 V; half of it must not move the wheel.
        let u = 0.5 * p.motor_resistance_ohm * p.motor_coulomb_friction_nm
            / p.motor_torque_constant_nm_per_a;
        for _ in 0..1000 {
            w.step(u, 1e-3);
        }
        assert_eq!(w.speed_rad_s, 0.0);
    }
}
