//! Differential-drive ground robot description (the Eurobot robot of the
//! UCLouvain LMECA2732 Robotics project report, group 5: "the report" below).
//!
//! Two driven wheels of radius `wheel_radius_m` on an axle of length
//! `track_width_m`, each driven by a brushed DC motor through a gearhead
//! (report §3, eqs. 1–4), with an incremental encoder on each wheel and a
//! rotating laser tower on top (report §4.2). Every numeric key carries its
//! SI unit in its name. The plant simulates this description and the agent
//! uses the same description as its nominal model.

use serde::{Deserialize, Serialize};

use crate::vehicle::VehicleError;

/// The control rate the wheel PI gains are designed for (period 1 ms), Hz:
/// ground robots need `sim.control_hz = sim.physics_hz =` this.
pub const GROUND_CONTROL_HZ: f64 = 1000.0;

/// Parameters of a differential-drive robot with DC motors, encoders and a
/// laser tower. Loaded from a vehicle file with `kind = "diff_drive"`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DiffDriveParams {
    pub name: String,
    /// Wheel radius `R` (report eq. 7), m.
    pub wheel_radius_m: f64,
    /// Distance between the wheel contact points `b` (report eq. 8), m.
    pub track_width_m: f64,
    /// Total mass `M` (report eq. 1), kg.
    pub mass_kg: f64,
    /// Yaw inertia of the whole robot about its centre (midpoint of the axle), kg·m².
    pub yaw_inertia_kg_m2: f64,
    /// Footprint: a rectangle of this length (along the heading), m. The axle
    /// is at the centre of the rectangle.
    pub body_length_m: f64,
    /// Footprint width (across the heading), m.
    pub body_width_m: f64,
    /// Armature resistance `R_a`, Ω.
    pub motor_resistance_ohm: f64,
    /// Armature inductance `L_a`, H (0 = neglected, current is quasi-static).
    pub motor_inductance_h: f64,
    /// Torque constant `k_t`, N·m/A.
    pub motor_torque_constant_nm_per_a: f64,
    /// Back-EMF constant `k_e`, V·s/rad (equal to `k_t` in SI for an ideal motor).
    pub motor_back_emf_v_s_per_rad: f64,
    /// Rotor (plus gearhead input) inertia `J_m`, motor side, kg·m².
    pub motor_rotor_inertia_kg_m2: f64,
    /// Viscous friction `K_v` (report eq. 2), motor side, N·m·s/rad.
    pub motor_viscous_friction_nm_s_per_rad: f64,
    /// Coulomb (dry) friction torque `C_f` (report eq. 2), motor side, N·m.
    pub motor_coulomb_friction_nm: f64,
    /// Gear ratio `ρ` = motor turns per wheel turn (report eq. 3), ≥ 1.
    pub gear_ratio: f64,
    /// Gearhead efficiency `η` in (0, 1] (report eq. 4).
    pub gear_efficiency: f64,
    /// Supply voltage: the command saturates at ±this value, V.
    pub voltage_limit_v: f64,
    /// Encoder counts per WHEEL revolution (after quadrature and gearing).
    pub encoder_ticks_per_rev: u32,
    /// Laser tower rotation rate, revolutions per second (counter-clockwise).
    pub tower_rate_hz: f64,
    /// Standard deviation of each detected edge angle, rad.
    pub tower_angle_noise_rad: f64,
    /// Radius of the retro-reflective beacon carried on top of this robot
    /// (what the opponent's tower sees, and how it occludes), m.
    pub own_beacon_radius_m: f64,
}

impl DiffDriveParams {
    /// Check every field; the message names the offending key.
    pub fn validate(&self) -> Result<(), VehicleError> {
        let bad = |message: String| {
            Err(VehicleError::Invalid {
                name: self.name.clone(),
                message,
            })
        };
        let positive = [
            ("wheel_radius_m", self.wheel_radius_m),
            ("track_width_m", self.track_width_m),
            ("mass_kg", self.mass_kg),
            ("yaw_inertia_kg_m2", self.yaw_inertia_kg_m2),
            ("body_length_m", self.body_length_m),
            ("body_width_m", self.body_width_m),
            ("motor_resistance_ohm", self.motor_resistance_ohm),
            (
                "motor_torque_constant_nm_per_a",
                self.motor_torque_constant_nm_per_a,
            ),
            (
                "motor_back_emf_v_s_per_rad",
                self.motor_back_emf_v_s_per_rad,
            ),
            ("motor_rotor_inertia_kg_m2", self.motor_rotor_inertia_kg_m2),
            ("gear_ratio", self.gear_ratio),
            ("gear_efficiency", self.gear_efficiency),
            ("voltage_limit_v", self.voltage_limit_v),
            ("tower_rate_hz", self.tower_rate_hz),
            ("own_beacon_radius_m", self.own_beacon_radius_m),
        ];
        let non_negative = [
            ("motor_inductance_h", self.motor_inductance_h),
            (
                "motor_viscous_friction_nm_s_per_rad",
                self.motor_viscous_friction_nm_s_per_rad,
            ),
            ("motor_coulomb_friction_nm", self.motor_coulomb_friction_nm),
            ("tower_angle_noise_rad", self.tower_angle_noise_rad),
        ];
        if let Err(message) = crate::vehicle::check_signs(&positive, &non_negative) {
            return bad(message);
        }
        if self.gear_efficiency > 1.0 {
            return bad(format!(
                "gear_efficiency must be in (0, 1], got {}",
                self.gear_efficiency
            ));
        }
        if self.gear_ratio < 1.0 {
            return bad(format!(
                "gear_ratio is motor turns per wheel turn and must be >= 1, got {}",
                self.gear_ratio
            ));
        }
        if self.encoder_ticks_per_rev == 0 {
            return bad("encoder_ticks_per_rev must be at least 1".into());
        }
        if self.body_width_m < self.track_width_m {
            return bad(format!(
                "body_width_m ({}) must cover the wheels (track_width_m = {})",
                self.body_width_m, self.track_width_m
            ));
        }
        if self.tower_rate_hz > 100.0 {
            return bad(format!(
                "tower_rate_hz = {} is above what a 1 kHz step resolves (<= 100)",
                self.tower_rate_hz
            ));
        }
        Ok(())
    }

    /// Radius of the circle circumscribing the footprint, m (used to inflate
    /// obstacles for planning and for robot–robot clearance).
    pub fn footprint_radius_m(&self) -> f64 {
        0.5 * self.body_length_m.hypot(self.body_width_m)
    }

    /// Distance from the robot centre (axle midpoint) to its back plate, m.
    pub fn back_offset_m(&self) -> f64 {
        0.5 * self.body_length_m
    }

    /// Back-EMF constant seen at the wheel, `k_e ρ`, V/(rad/s of the wheel).
    pub fn wheel_back_emf_v_per_rad_s(&self) -> f64 {
        self.motor_back_emf_v_s_per_rad * self.gear_ratio
    }

    /// Torque constant seen at the wheel, `ρ η k_t`, N·m/A.
    pub fn wheel_torque_constant_nm_per_a(&self) -> f64 {
        self.gear_ratio * self.gear_efficiency * self.motor_torque_constant_nm_per_a
    }

    /// Inertia reflected to one wheel for straight-line motion (report eq. 4
    /// multiplied by `ρ² η`): `J_m ρ² η + M R²/2`, kg·m².
    pub fn wheel_inertia_translation_kg_m2(&self) -> f64 {
        self.motor_rotor_inertia_kg_m2 * self.gear_ratio.powi(2) * self.gear_efficiency
            + 0.5 * self.mass_kg * self.wheel_radius_m.powi(2)
    }

    /// Wheel-side viscous friction `ρ² η K_v`, N·m·s/rad.
    pub fn wheel_viscous_friction_nm_s_per_rad(&self) -> f64 {
        self.motor_viscous_friction_nm_s_per_rad * self.gear_ratio.powi(2) * self.gear_efficiency
    }

    /// No-load wheel speed at the voltage limit (friction neglected), rad/s.
    pub fn max_wheel_speed_rad_s(&self) -> f64 {
        self.voltage_limit_v / self.wheel_back_emf_v_per_rad_s()
    }

    /// Encoder resolution, rad of wheel per tick.
    pub fn rad_per_tick(&self) -> f64 {
        std::f64::consts::TAU / f64::from(self.encoder_ticks_per_rev)
    }
}

#[cfg(test)]
mod tests {
    use crate::vehicle::{default_vehicle_dir, VehicleSpec};
    use std::path::Path;

    fn eurobot_text() -> String {
        std::fs::read_to_string(default_vehicle_dir().join("eurobot.toml")).unwrap()
    }

    #[test]
    fn eurobot_file_loads_and_is_consistent() {
        let spec = VehicleSpec::resolve("eurobot", &default_vehicle_dir()).unwrap();
        let VehicleSpec::DiffDrive(p) = spec else {
            panic!("eurobot.toml must be kind = \"diff_drive\"");
        };
        // Top speed between 1 and 2.5 m/s: a Eurobot robot, not a toy or a car.
        let v_max = p.max_wheel_speed_rad_s() * p.wheel_radius_m;
        assert!(v_max > 1.0 && v_max < 2.5, "v_max = {v_max}");
        // Mechanical time constant of the loaded motor, 10–100 ms.
        let tau = p.wheel_inertia_translation_kg_m2() * p.motor_resistance_ohm
            / (p.wheel_back_emf_v_per_rad_s() * p.wheel_torque_constant_nm_per_a());
        assert!(tau > 0.01 && tau < 0.1, "tau = {tau}");
        assert!(p.footprint_radius_m() < 0.25);
    }

    #[test]
    fn bad_values_are_rejected_with_the_key_named() {
        let text = eurobot_text();
        for (from, to, key) in [
            (
                "gear_efficiency = 0.8",
                "gear_efficiency = 1.3",
                "gear_efficiency",
            ),
            (
                "wheel_radius_m = 0.03",
                "wheel_radius_m = -0.03",
                "wheel_radius_m",
            ),
            (
                "encoder_ticks_per_rev = 38000",
                "encoder_ticks_per_rev = 0",
                "encoder_ticks_per_rev",
            ),
        ] {
            assert!(text.contains(from), "fixture lost '{from}'");
            let broken = text.replace(from, to);
            let err = VehicleSpec::from_toml(&broken, Path::new("e.toml")).unwrap_err();
            assert!(err.to_string().contains(key), "{err}");
        }
        let typo = text.replace("mass_kg", "mass_kgs");
        assert!(VehicleSpec::from_toml(&typo, Path::new("e.toml")).is_err());
    }
}
