//! Certification (SPEC §3, §4): the tube of a plan recomputed by the **sound** propagation of
//! [`firmware_core::tube`] on a fine grid (at least the control rate), with `α(t)` linear
//! between plan knots and the forcing bounded over every fine step from a sound box of the
//! reference ([`firmware_core::reference::ReferenceBounds`] with the trajectory's jerk
//! bound). A planner optimises with a cruder discretisation; what it reports and checks its
//! constraints against is this.

use crate::trajectory::Trajectory;
use firmware_core::boundary_layer::SlidingGains;
use firmware_core::model::{Model, Uncertainty};
use firmware_core::reference::ReferenceBounds;
use firmware_core::tube::{forcing_bound, TubeState};
use nalgebra::SVector;

/// The certified tube: values at the plan knots, and the worst values between them.
#[derive(Clone, Debug, PartialEq)]
pub struct CertifiedTube<const M: usize> {
    /// `Φ` at each knot.
    pub phi: Vec<SVector<f64, M>>,
    /// `Ω` at each knot.
    pub omega: Vec<SVector<f64, M>>,
    /// Largest `Φ` on the fine grid over each knot interval (index `k` is `[t_k, t_{k+1}]`).
    pub phi_max: Vec<SVector<f64, M>>,
    /// Largest `Ω` on the fine grid over each knot interval.
    pub omega_max: Vec<SVector<f64, M>>,
    /// Fine-grid points visited.
    pub points: usize,
    /// Fine step used.
    pub fine_dt: f64,
}

impl<const M: usize> CertifiedTube<M> {
    /// The largest certified `(Φ, Ω)` from knot `k` to the next (`phi_max[k]`,
    /// `omega_max[k]`), or the values at the last knot for `k = N`: the row of `plan.csv`
    /// at knot `k` (`Phimax`, `Omegamax`). `None` past the last knot.
    pub fn row_maxima(&self, k: usize) -> Option<(SVector<f64, M>, SVector<f64, M>)> {
        match (self.phi_max.get(k), self.omega_max.get(k)) {
            (Some(p), Some(o)) => Some((*p, *o)),
            _ => Some((*self.phi.get(k)?, *self.omega.get(k)?)),
        }
    }
}

/// Sound forcing bound `w̄` over `[t0, t1]` for the reference (SPEC §3).
pub fn forcing_over<const M: usize, const P: usize>(
    model: &impl Model<f64, M, P>,
    unc: &Uncertainty<f64, M, P>,
    gains: &SlidingGains<f64, M>,
    reference: &dyn Trajectory<M>,
    t0: f64,
    t1: f64,
) -> Option<SVector<f64, M>> {
    let b = ReferenceBounds::over_step(
        &reference.sample(t0),
        &reference.sample(t1),
        t1 - t0,
        &reference.jerk_bound(),
    )
    .ok()?;
    Some(forcing_bound(model, unc, gains, &b))
}

/// Propagates the tube soundly over the knots `t` with bandwidth knots `alpha` (linear in
/// between), on fine steps of at most `fine_dt`. `None` on invalid input (`α ≤ 0`, …).
#[allow(clippy::too_many_arguments)]
pub fn certify_tube<const M: usize, const P: usize>(
    model: &impl Model<f64, M, P>,
    unc: &Uncertainty<f64, M, P>,
    gains: &SlidingGains<f64, M>,
    reference: &dyn Trajectory<M>,
    t: &[f64],
    alpha: &[SVector<f64, M>],
    phi0: SVector<f64, M>,
    omega0: SVector<f64, M>,
    fine_dt: f64,
) -> Option<CertifiedTube<M>> {
    if t.len() != alpha.len() || t.is_empty() || !fine_dt.is_finite() || fine_dt <= 0.0 {
        return None;
    }
    let mut tube = TubeState::new(phi0, omega0).ok()?;
    let mut out = CertifiedTube {
        phi: vec![phi0],
        omega: vec![omega0],
        phi_max: Vec::new(),
        omega_max: Vec::new(),
        points: 1,
        fine_dt,
    };
    for k in 0..t.len() - 1 {
        let (ta, tb) = (t[k], t[k + 1]);
        let n = ((tb - ta) / fine_dt).ceil().max(1.0) as usize;
        let h = (tb - ta) / n as f64;
        let (mut pmax, mut omax) = (*tube.phi(), *tube.omega());
        for j in 0..n {
            let (s0, s1) = (ta + j as f64 * h, ta + (j + 1) as f64 * h);
            let lerp = |s: f64| alpha[k] + (alpha[k + 1] - alpha[k]) * ((s - ta) / (tb - ta));
            let w = forcing_over(model, unc, gains, reference, s0, s1)?;
            tube = tube
                .propagate(h, &lerp(s0), &lerp(s1), &w, gains.lambda())
                .ok()?;
            pmax = pmax.zip_map(tube.phi(), f64::max);
            omax = omax.zip_map(tube.omega(), f64::max);
            out.points += 1;
        }
        out.phi.push(*tube.phi());
        out.omega.push(*tube.omega());
        out.phi_max.push(pmax);
        out.omega_max.push(omax);
    }
    Some(out)
}
