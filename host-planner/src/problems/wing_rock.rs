//! Wing-rock bandwidth optimisation (thesis Problems 7 and 10, Tables 4.3 and 4.4): the
//! [`BandwidthProblem`] of the wing-rock model along a scenario's roll reference.

use super::bandwidth::{BandwidthProblem, BandwidthSpec};
use crate::scenario::WingRockScenario;
use crate::trajectory::{MinJerkMove, MinJerkSteps};
use crate::Error;
use firmware_core::models::WingRock;
use nalgebra::Vector1;

/// Problem 7/10 for wing rock: the model of thesis (4.5), four parameters, a roll
/// reference of minimum-jerk moves.
pub type WingRockProblem = BandwidthProblem<WingRock, MinJerkSteps<1>, 4>;

impl From<&WingRockScenario> for BandwidthSpec<4> {
    fn from(sc: &WingRockScenario) -> Self {
        BandwidthSpec {
            theta_lo: sc.theta_lo,
            theta_hi: sc.theta_hi,
            disturbance_bound: [sc.disturbance_bound],
            eta: [sc.eta],
            lambda: [sc.lambda],
            alpha_lo: sc.alpha_lo,
            alpha_hi: sc.alpha_hi,
            alpha_rate_max: sc.alpha_rate_max,
            alpha0: [sc.alpha0],
            phi0: [sc.phi0],
            omega0: [sc.omega0],
            omega_max: [sc.omega_max],
            t_final: sc.t_final,
            dt: sc.dt,
            certify_dt: sc.certify_dt,
            weight_alpha: sc.weight_alpha,
            u_max: sc.u_max.map(|u| [u]),
            input_gain_bound: [[sc.input_gain_bound]],
        }
    }
}

impl WingRockProblem {
    /// Builds the problem from a validated scenario: its box and bounds, its roll moves as
    /// the reference.
    pub fn new(sc: &WingRockScenario) -> Result<Self, Error> {
        let moves = sc
            .reference
            .iter()
            .map(|m| MinJerkMove {
                t0: m.t0,
                t1: m.t1,
                from: Vector1::new(m.from),
                to: Vector1::new(m.to),
            })
            .collect();
        let start = Vector1::new(sc.reference.first().map_or(0.0, |m| m.from));
        let reference = MinJerkSteps::new(start, moves)?;
        Self::with_model(WingRock, &BandwidthSpec::from(sc), reference)
    }
}
