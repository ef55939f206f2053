//! Vehicle description files (TOML). Every numeric key carries its SI unit
//! in its name (`mass_kg`, `motor_tau_s`, ...). Files live in
//! `sim-plant/vehicles/`; the plant simulates them and the agent uses the
//! same description as its (nominal) model.

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Error reading or validating a vehicle file.
#[derive(Debug, thiserror::Error)]
pub enum VehicleError {
    #[error("cannot read vehicle file {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("vehicle file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("vehicle {name}: {message}")]
    Invalid { name: String, message: String },
    #[error("unknown vehicle '{0}' (looked for {1})")]
    NotFound(String, PathBuf),
}

/// One rotor of a multirotor.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Rotor {
    /// Hub position relative to the centre of mass, body frame, m.
    pub position_m: [f64; 3],
    /// Sign of the yaw reaction torque `k_m Ω²` about +z body (+1 or −1).
    pub direction: f64,
}

/// A multirotor as modelled by RotorPy (Folk, Paulos & Kumar 2023):
/// thrust `k_eta Ω²` along +z body, yaw torque `direction · k_m Ω²`,
/// rotor drag and induced inflow `H = −Ω diag(k_d, k_d, k_z) v_hub`,
/// first-order motor lag with time constant `motor_tau_s`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MultirotorParams {
    pub name: String,
    pub mass_kg: f64,
    /// Diagonal of the inertia tensor about the centre of mass, body frame, kg·m².
    pub inertia_kg_m2: [f64; 3],
    pub rotors: Vec<Rotor>,
    /// Thrust coefficient, N/(rad/s)².
    pub k_eta_n_per_rad_s2: f64,
    /// Yaw-moment coefficient, N·m/(rad/s)².
    pub k_m_nm_per_rad_s2: f64,
    /// Rotor drag coefficient (in-plane), kg/rad.
    pub k_d_kg_per_rad: f64,
    /// Induced inflow coefficient (axial), kg/rad.
    pub k_z_kg_per_rad: f64,
    /// First-order motor time constant, s.
    pub motor_tau_s: f64,
    pub rotor_speed_min_rad_s: f64,
    pub rotor_speed_max_rad_s: f64,
    /// Radius of the sphere used for vehicle-vehicle collisions, m.
    pub collision_radius_m: f64,
    /// Full extents (x, y, z) of the oriented box used against world boxes, m.
    pub body_box_m: [f64; 3],
}

/// The vehicle kinds a file may describe, tagged by `kind`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum VehicleSpec {
    Multirotor(MultirotorParams),
    DiffDrive(crate::diff_drive::DiffDriveParams),
}

impl VehicleSpec {
    pub fn name(&self) -> &str {
        match self {
            VehicleSpec::Multirotor(m) => &m.name,
            VehicleSpec::DiffDrive(d) => &d.name,
        }
    }

    /// Parse a vehicle description from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, VehicleError> {
        let spec: VehicleSpec = toml::from_str(text).map_err(|e| VehicleError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Read and validate a vehicle file.
    pub fn load(path: &Path) -> Result<Self, VehicleError> {
        let text = std::fs::read_to_string(path).map_err(|source| VehicleError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Resolve a vehicle by name (`crazyflie`) in `dir`, or by a path to a file.
    pub fn resolve(name_or_path: &str, dir: &Path) -> Result<Self, VehicleError> {
        let as_path = Path::new(name_or_path);
        if as_path.extension().is_some() || name_or_path.contains('/') {
            return Self::load(as_path);
        }
        let candidate = dir.join(format!("{name_or_path}.toml"));
        if !candidate.exists() {
            return Err(VehicleError::NotFound(name_or_path.to_string(), candidate));
        }
        Self::load(&candidate)
    }

    pub fn validate(&self) -> Result<(), VehicleError> {
        match self {
            VehicleSpec::Multirotor(m) => m.validate(),
            VehicleSpec::DiffDrive(d) => d.validate(),
        }
    }

    /// The shipped multirotor `name` ([`default_vehicle_dir`]).
    pub fn shipped_multirotor(name: &str) -> Result<MultirotorParams, VehicleError> {
        match Self::resolve(name, &default_vehicle_dir())? {
            VehicleSpec::Multirotor(m) => Ok(m),
            VehicleSpec::DiffDrive(_) => Err(VehicleError::Invalid {
                name: name.to_string(),
                message: "is a diff_drive vehicle, not a multirotor".into(),
            }),
        }
    }

    /// The shipped differential-drive robot `name` ([`default_vehicle_dir`]).
    pub fn shipped_diff_drive(
        name: &str,
    ) -> Result<crate::diff_drive::DiffDriveParams, VehicleError> {
        match Self::resolve(name, &default_vehicle_dir())? {
            VehicleSpec::DiffDrive(d) => Ok(d),
            VehicleSpec::Multirotor(_) => Err(VehicleError::Invalid {
                name: name.to_string(),
                message: "is a multirotor, not a diff_drive vehicle".into(),
            }),
        }
    }
}

/// Directory of the vehicle files shipped with the project.
pub fn default_vehicle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sim-plant/vehicles")
}

/// The sign rules of a parameter file: every `positive` value finite and
/// `> 0`, every `non_negative` one finite and `>= 0`; the message names the
/// first key that breaks them.
pub(crate) fn check_signs(
    positive: &[(&str, f64)],
    non_negative: &[(&str, f64)],
) -> Result<(), String> {
    if let Some((key, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
        return Err(format!("{key} must be a positive number, got {v}"));
    }
    if let Some((key, v)) = non_negative
        .iter()
        .find(|(_, v)| !(v.is_finite() && *v >= 0.0))
    {
        return Err(format!("{key} must be a non-negative number, got {v}"));
    }
    Ok(())
}

impl MultirotorParams {
    pub fn validate(&self) -> Result<(), VehicleError> {
        let bad = |message: String| {
            Err(VehicleError::Invalid {
                name: self.name.clone(),
                message,
            })
        };
        let positive = [
            ("mass_kg", self.mass_kg),
            ("inertia_kg_m2[0]", self.inertia_kg_m2[0]),
            ("inertia_kg_m2[1]", self.inertia_kg_m2[1]),
            ("inertia_kg_m2[2]", self.inertia_kg_m2[2]),
            ("k_eta_n_per_rad_s2", self.k_eta_n_per_rad_s2),
            ("k_m_nm_per_rad_s2", self.k_m_nm_per_rad_s2),
            ("rotor_speed_max_rad_s", self.rotor_speed_max_rad_s),
            ("collision_radius_m", self.collision_radius_m),
        ];
        let non_negative = [
            ("k_d_kg_per_rad", self.k_d_kg_per_rad),
            ("k_z_kg_per_rad", self.k_z_kg_per_rad),
            ("motor_tau_s", self.motor_tau_s),
            ("rotor_speed_min_rad_s", self.rotor_speed_min_rad_s),
        ];
        if let Err(message) = check_signs(&positive, &non_negative) {
            return bad(message);
        }
        if self.rotor_speed_min_rad_s >= self.rotor_speed_max_rad_s {
            return bad("rotor_speed_min_rad_s must be below rotor_speed_max_rad_s".into());
        }
        if self.rotors.len() != 4 {
            return bad(format!(
                "only quadrotors (4 rotors) are supported, got {}",
                self.rotors.len()
            ));
        }
        for (i, r) in self.rotors.iter().enumerate() {
            if r.direction != 1.0 && r.direction != -1.0 {
                return bad(format!("rotors[{i}].direction must be +1 or -1"));
            }
            if r.position_m.iter().any(|x| !x.is_finite()) {
                return bad(format!("rotors[{i}].position_m must be finite"));
            }
        }
        if self.body_box_m.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return bad("body_box_m must be three positive extents".into());
        }
        if self.allocation_matrix().try_inverse().is_none() {
            return bad("rotor layout gives a singular allocation matrix".into());
        }
        Ok(())
    }

    pub fn inertia(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.inertia_kg_m2))
    }

    pub fn rotor_position(&self, i: usize) -> Vector3<f64> {
        Vector3::from(self.rotors[i].position_m)
    }

    /// Map from rotor thrusts `f_i = k_eta Ω_i²` to collective thrust and
    /// body moments `[T, Mx, My, Mz]` (rotors thrust along +z body):
    /// row 0 all ones; rows 1–2 the x/y components of `r_i × e_z`
    /// (`(y_i, −x_i)`); row 3 `direction_i · k_m / k_eta`.
    pub fn allocation_matrix(&self) -> Matrix4<f64> {
        let k = self.k_m_nm_per_rad_s2 / self.k_eta_n_per_rad_s2;
        let mut a = Matrix4::zeros();
        for (i, r) in self.rotors.iter().enumerate() {
            a[(0, i)] = 1.0;
            a[(1, i)] = r.position_m[1];
            a[(2, i)] = -r.position_m[0];
            a[(3, i)] = r.direction * k;
        }
        a
    }

    /// Rotor speed at which the rotors together carry the weight, rad/s.
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.mass_kg * crate::G / (self.rotors.len() as f64 * self.k_eta_n_per_rad_s2)).sqrt()
    }

    /// Largest collective thrust the rotors can produce, N.
    pub fn max_thrust_n(&self) -> f64 {
        self.rotors.len() as f64 * self.k_eta_n_per_rad_s2 * self.rotor_speed_max_rad_s.powi(2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> MultirotorParams {
        match VehicleSpec::resolve(name, &default_vehicle_dir()).unwrap() {
            VehicleSpec::Multirotor(m) => m,
            VehicleSpec::DiffDrive(d) => panic!("{name} is a diff_drive vehicle: {}", d.name),
        }
    }

    #[test]
    fn crazyflie_file_matches_rotorpy_parameters() {
        let cf = shipped("crazyflie");
        assert_eq!(cf.mass_kg, 0.03);
        assert_eq!(cf.inertia_kg_m2, [1.43e-5, 1.43e-5, 2.89e-5]);
        assert_eq!(cf.k_eta_n_per_rad_s2, 2.3e-8);
        assert_eq!(cf.k_m_nm_per_rad_s2, 7.8e-10);
        assert_eq!(cf.motor_tau_s, 0.072);
        let d = 0.043 * std::f64::consts::FRAC_1_SQRT_2;
        let expect = [[d, d], [d, -d], [-d, -d], [-d, d]];
        for (r, e) in cf.rotors.iter().zip(expect) {
            assert!(
                (r.position_m[0] - e[0]).abs() < 1e-12 && (r.position_m[1] - e[1]).abs() < 1e-12
            );
        }
        let dirs: Vec<f64> = cf.rotors.iter().map(|r| r.direction).collect();
        assert_eq!(dirs, vec![1.0, -1.0, 1.0, -1.0]);
        // Hover speed: sqrt(m g / (4 k_eta)) ≈ 1788.5 rad/s (RotorPy's default initial rotor speed).
        assert!((cf.hover_rotor_speed() - 1788.53).abs() < 0.1);
    }

    #[test]
    fn heavy_vehicle_is_valid_and_different() {
        let h = shipped("hummingbird");
        assert!(h.mass_kg >= 0.4);
        assert!(h.hover_rotor_speed() < h.rotor_speed_max_rad_s * 0.8);
    }

    #[test]
    fn bad_files_are_rejected_with_a_reason() {
        let text = std::fs::read_to_string(default_vehicle_dir().join("crazyflie.toml")).unwrap();
        let broken = text.replace("mass_kg = 0.03", "mass_kg = -1.0");
        let err = VehicleSpec::from_toml(&broken, Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("mass_kg"), "{err}");
        let typo = text.replace("mass_kg", "mass_kgg");
        let err = VehicleSpec::from_toml(&typo, Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("x.toml"), "{err}");
        assert!(VehicleSpec::resolve("nope", &default_vehicle_dir()).is_err());
    }
}
