//! Measurement updates: the unscented update and the per-sensor models.
//!
//! # Updates
//!
//! All updates use the same unscented update: sigma points from `(x̂, P)`,
//! predicted measurements `zᵢ = h(χᵢ)`, `ẑ = Σ wᵢ zᵢ`,
//! `S = Σ w꜀ᵢ (zᵢ − ẑ)(zᵢ − ẑ)ᵀ + R`, `C = Σ w꜀ᵢ δxᵢ (zᵢ − ẑ)ᵀ`, `K = C S⁻¹`,
//! `δx = K (z − ẑ)`, `P ← P − K S Kᵀ`, then `x̂ ← x̂ ⊞ δx` and the reset
//! `P ← G P Gᵀ`, `G_θθ = I − ½⌊δθ⌋×` (Solà, "Quaternion kinematics for the
//! error-state Kalman filter", 2017, eq. 287). Measurement models:
//!
//! * motion capture (6-D): `h = [p; Log(q̂⁻¹ ⊗ q)]`, `z = [p_m; Log(q̂⁻¹ ⊗ q_m)]`
//!   (mocap attitude noise is modelled as `q_m = q ⊗ Exp(n)`, n body frame);
//! * GPS (6-D): `h = [p; v]` in the local world frame;
//! * barometer (1-D): `h = p_z + b_b`.
//!
//! Each update is gated by its normalised innovation squared
//! `d² = νᵀ S⁻¹ ν` against the χ² quantile of its dimension at
//! [`UkfConfig::gate_probability`](super::UkfConfig::gate_probability) (tables in [`chi2`](crate::estimation::chi2)). Because `S`
//! contains the propagated `P`, the gate widens honestly during a dropout.

use nalgebra::{Cholesky, Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;

use super::model::{ErrVec, NominalState, IDX_P, IDX_TH, N};
use super::unscented::{chol_lower, NSIG};
use super::{EstimationError, UkfCore};

/// Which absolute sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Sensor {
    Mocap,
    Gps,
    Baro,
}

/// Result of one unscented update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    pub sensor: Sensor,
    /// Measurement time stamp, s.
    pub t: f64,
    /// Normalised innovation squared `νᵀ S⁻¹ ν`.
    pub nis: f64,
    /// Gate threshold used (∞ when re-fused on replay).
    pub gate: f64,
    pub accepted: bool,
    /// |δp| of the correction, m (0 if rejected).
    pub jump_pos_m: f64,
    /// |δθ| of the correction, rad.
    pub jump_att_rad: f64,
    /// Size of the position correction in prior σ: `√(δpᵀ P_pp⁻¹ δp)`.
    pub jump_pos_nsigma: f64,
}

impl UkfCore {
    /// Generic unscented update for an `M`-dimensional measurement `z` with
    /// model `h` and noise `r`; rejected (state untouched) if NIS > `gate`.
    fn ut_update<const M: usize>(
        &mut self,
        sensor: Sensor,
        t: f64,
        h: impl Fn(&NominalState) -> SVector<f64, M>,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let l = chol_lower(&self.p)? * self.w.scale;
        let z0 = h(&self.x);
        let mut zp = SMatrix::<f64, M, NSIG>::zeros();
        let mut zhat = z0 * self.w.wm0;
        for i in 0..N {
            let col: ErrVec = l.column(i).into_owned();
            let a = h(&self.x.boxplus(&col));
            let b = h(&self.x.boxplus(&(-col)));
            zhat += (a + b) * self.w.wi;
            zp.set_column(i, &a);
            zp.set_column(N + i, &b);
        }
        let d0 = z0 - zhat;
        let mut s = d0 * d0.transpose() * self.w.wc0 + r;
        // Cross covariance: the error of sigma point ±i is ±Lᵢ, so
        // C = Σᵢ wᵢ Lᵢ (zᵢ⁺ − zᵢ⁻)ᵀ = wᵢ L Dᵀ (the ẑ terms cancel).
        let mut dz = SMatrix::<f64, M, N>::zeros();
        for i in 0..N {
            dz.set_column(i, &(zp.column(i) - zp.column(N + i)));
        }
        let c = l * dz.transpose() * self.w.wi;
        for mut col in zp.column_iter_mut() {
            col -= zhat;
        }
        s += zp * zp.transpose() * self.w.wi;
        let s = 0.5 * (s + s.transpose());
        let nu = z - zhat;
        let chol_s = Cholesky::new(s).ok_or(EstimationError::CovarianceNotPd)?;
        let nis = nu.dot(&chol_s.solve(&nu));
        if !nis.is_finite() {
            return Err(EstimationError::CovarianceNotPd);
        }
        let mut report = UpdateReport {
            sensor,
            t,
            nis,
            gate,
            accepted: false,
            jump_pos_m: 0.0,
            jump_att_rad: 0.0,
            jump_pos_nsigma: 0.0,
        };
        if nis > gate {
            return Ok(report);
        }
        // K = C S⁻¹  ⇔  Kᵀ = S⁻¹ Cᵀ.
        let k = chol_s.solve(&c.transpose()).transpose();
        let dx = k * nu;
        let dp: Vector3<f64> = dx.fixed_rows::<3>(IDX_P).into_owned();
        let dth: Vector3<f64> = dx.fixed_rows::<3>(IDX_TH).into_owned();
        let ppp: Matrix3<f64> = self.p.fixed_view::<3, 3>(IDX_P, IDX_P).into_owned();
        report.jump_pos_nsigma = Cholesky::new(ppp)
            .map(|ch| dp.dot(&ch.solve(&dp)).max(0.0).sqrt())
            .unwrap_or(f64::INFINITY);
        report.jump_pos_m = dp.norm();
        report.jump_att_rad = dth.norm();
        report.accepted = true;
        // P − K S Kᵀ = P − C Kᵀ.
        let mut p = self.p - c * k.transpose();
        // Reset Jacobian for the right-perturbed rotation vector, applied to
        // the attitude rows and columns only: P ← G P Gᵀ.
        let g = Matrix3::identity() - so3::hat(&dth) * 0.5;
        let rows = g * p.fixed_rows::<3>(IDX_TH);
        p.fixed_rows_mut::<3>(IDX_TH).copy_from(&rows);
        let cols = p.fixed_columns::<3>(IDX_TH) * g.transpose();
        p.fixed_columns_mut::<3>(IDX_TH).copy_from(&cols);
        self.p = 0.5 * (p + p.transpose());
        self.x = self.x.boxplus(&dx);
        Ok(report)
    }

    /// Motion-capture pose update (6-D).
    pub fn update_mocap(
        &mut self,
        t: f64,
        p_m: &Vector3<f64>,
        q_m: &UnitQuaternion<f64>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let q_inv = self.x.q.inverse();
        let h = move |x: &NominalState| {
            let mut z = SVector::<f64, 6>::zeros();
            z.fixed_rows_mut::<3>(0).copy_from(&x.p);
            z.fixed_rows_mut::<3>(3)
                .copy_from(&so3::log(&(q_inv * x.q)));
            z
        };
        let mut z = SVector::<f64, 6>::zeros();
        z.fixed_rows_mut::<3>(0).copy_from(p_m);
        z.fixed_rows_mut::<3>(3)
            .copy_from(&so3::log(&(q_inv * q_m)));
        let r = self.r_mocap;
        self.ut_update(Sensor::Mocap, t, h, &z, &r, gate)
    }

    /// GPS position + velocity update (6-D).
    pub fn update_gps(
        &mut self,
        t: f64,
        p_m: &Vector3<f64>,
        v_m: &Vector3<f64>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let h = |x: &NominalState| {
            let mut z = SVector::<f64, 6>::zeros();
            z.fixed_rows_mut::<3>(0).copy_from(&x.p);
            z.fixed_rows_mut::<3>(3).copy_from(&x.v);
            z
        };
        let mut z = SVector::<f64, 6>::zeros();
        z.fixed_rows_mut::<3>(0).copy_from(p_m);
        z.fixed_rows_mut::<3>(3).copy_from(v_m);
        let r = self.r_gps;
        self.ut_update(Sensor::Gps, t, h, &z, &r, gate)
    }

    /// Barometric altitude update (1-D).
    pub fn update_baro(
        &mut self,
        t: f64,
        z_m: f64,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let h = |x: &NominalState| SVector::<f64, 1>::new(x.p.z + x.bb);
        let r = self.r_baro;
        self.ut_update(Sensor::Baro, t, h, &SVector::<f64, 1>::new(z_m), &r, gate)
    }
}
