//! Unscented propagation of the state and covariance on the IMU.
//!
//! # Propagation (IMU as process input)
//!
//! Between two IMU samples the input is linearly interpolated and evaluated
//! at the midpoint of each sub-step (trapezoidal rule for whole steps).
//! Every one of the 2n sigma points `χᵢ = x̂ ⊞ (±√(n+λ) Lᵢ)`, `L Lᵀ = P`, is
//! pushed through (2); the propagated centre point `χ₀⁺` is the chart origin,
//! errors are `eᵢ = χᵢ⁺ ⊟ χ₀⁺` (rotation part `Log(q₀⁺⁻¹ ⊗ qᵢ⁺)`), the mean
//! error is `ē = Σ wᵢ eᵢ` and the new nominal is `χ₀⁺ ⊞ ē` (one-step
//! averaging of the error vectors around the nominal, as in USQUE):
//!
//! ```text
//! P⁺ = Σᵢ w꜀ᵢ (eᵢ − ē)(eᵢ − ē)ᵀ + Q_d(Δt)                                (3)
//! ```
//!
//! The process model (2) and the noise `Q_d` (4) are in [`super::model`].

use nalgebra::SMatrix;

use super::model::{ErrVec, ImuInput, N};
use super::unscented::{chol_lower, gram, NSIG};
use super::{EstimationError, Ukf, UkfCore, T_EPS};

impl UkfCore {
    /// Unscented propagation over `dt` with IMU input `u`, eqs. (2)–(4).
    pub fn predict(&mut self, u: &ImuInput, dt: f64) -> Result<(), EstimationError> {
        if dt.is_nan() || dt <= 0.0 || !dt.is_finite() {
            return Err(EstimationError::BadTimeStep(dt));
        }
        let l = chol_lower(&self.p)? * self.w.scale;
        let x0 = self.f(&self.x, u, dt);
        let mut dev = SMatrix::<f64, N, NSIG>::zeros();
        let mut mean = ErrVec::zeros();
        for i in 0..N {
            let col: ErrVec = l.column(i).into_owned();
            let ep = self.f(&self.x.boxplus(&col), u, dt).boxminus(&x0);
            let em = self.f(&self.x.boxplus(&(-col)), u, dt).boxminus(&x0);
            mean += ep + em;
            dev.set_column(i, &ep);
            dev.set_column(N + i, &em);
        }
        mean *= self.w.wi;
        for mut c in dev.column_iter_mut() {
            c -= mean;
        }
        let mut p = gram(&dev) * self.w.wi + mean * mean.transpose() * self.w.wc0;
        p += self.process_noise(dt);
        self.x = x0.boxplus(&mean);
        self.p = 0.5 * (p + p.transpose());
        Ok(())
    }
}

impl Ukf {
    /// Propagate from `ta` to `tb` inside the IMU interval `[t0, t1]`, in
    /// sub-steps of at most `max_step_s`, input interpolated at midpoints.
    pub(super) fn advance(
        &mut self,
        ta: f64,
        tb: f64,
        t0: f64,
        u0: &ImuInput,
        t1: f64,
        u1: &ImuInput,
    ) -> Result<(), EstimationError> {
        let span = tb - ta;
        if span <= T_EPS {
            return Ok(());
        }
        let steps = (span / self.cfg.max_step_s).ceil().max(1.0);
        let h = span / steps;
        let len = (t1 - t0).max(T_EPS);
        for i in 0..steps as usize {
            let mid = ta + (i as f64 + 0.5) * h;
            let u = u0.lerp(u1, ((mid - t0) / len).clamp(0.0, 1.0));
            self.core.predict(&u, h)?;
        }
        Ok(())
    }
}
