//! One control period of the ancillary controller: the composition the node runs on every
//! measurement and the harness's closed-loop runner flies, so Monte Carlo campaigns and tube
//! property tests exercise the shipped step (SPEC §2, §3; DESIGN "The node").
//!
//! A period `[t_k, t_k + h]` in the order the guarantees need:
//!
//! ```text
//! 1. command   u_k from x_k, the reference at t_k, Φ_k and α_k                 (3.17), (3.18)
//!              — sent at once: nothing after this delays the actuator
//! 2. monitor   |s_k| ≤ Φ_k, |ỹ_k| ≤ Ω_k, |ė_k| ≤ Φ_k + λΩ_k                     Theorem 1
//! 3. forcing   w̄ ≥ w(x*(t)) over the step, from the reference's bounds          (3.22), (3.24)
//!              plus the held-command excess E                                   SPEC §3 sampled data
//! 4. tube      Φ_{k+1}, Ω_{k+1} by the sound exponential step with α_min and w̄ + E
//! ```
//!
//! [`Tracker::command`] is step 1 and [`Tracker::advance`] steps 2–4; the node sends the
//! Command between the two.

use crate::boundary_layer::{BoundaryLayerController, ControlOutput, SlidingGains};
use crate::model::{Model, OutputState, Uncertainty};
use crate::reference::{Reference, ReferenceBounds};
use crate::tube::{forcing_bound, hold_excess, monitor, HeldStep, TubeReport, TubeState};
use crate::{InputError, Real};
use nalgebra::SVector;

/// The reference over one period: its sample at `t_k`, `α` there, its bounds over the step
/// (with the acceleration's change from `ÿ*(t_k)`) and the least `α` over the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodReference<T: Real, const M: usize> {
    /// `(y*, ẏ*, ÿ*)` at `t_k`.
    pub reference: Reference<T, M>,
    /// `α(t_k)` (the controller's bandwidth).
    pub alpha: SVector<T, M>,
    /// Bounds of the reference over `[t_k, t_k + h]`.
    pub bounds: ReferenceBounds<T, M>,
    /// `min α` over the step (the tube step's rate).
    pub alpha_min: SVector<T, M>,
}

/// What steps 2–4 of a period found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodReport<T: Real, const M: usize> {
    /// The monitor at `t_k` against the tube of `t_k`.
    pub monitor: TubeReport<T, M>,
    /// The forcing the step used, `w̄ + E`.
    pub forcing: SVector<T, M>,
    /// The held-command excess `E` within it (zero for gentle plans).
    pub excess: SVector<T, M>,
    /// The tube at `t_k + h`.
    pub next: TubeState<T, M>,
}

/// The boundary-layer controller with its tube: one period at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracker<T: Real, const M: usize> {
    controller: BoundaryLayerController<T, M>,
    tube: TubeState<T, M>,
}

impl<T: Real, const M: usize> Tracker<T, M> {
    /// A tracker starting from `tube` (the plan's `Φ0`, `Ω0`).
    pub fn new(gains: SlidingGains<T, M>, tube: TubeState<T, M>) -> Self {
        Self {
            controller: BoundaryLayerController::new(gains),
            tube,
        }
    }
    /// The tube at the current period's start.
    pub fn tube(&self) -> &TubeState<T, M> {
        &self.tube
    }
    /// The gains.
    pub fn gains(&self) -> &SlidingGains<T, M> {
        self.controller.gains()
    }
    /// Step 1: the command for state `x` (module docs).
    pub fn command<const P: usize>(
        &self,
        model: &impl Model<T, M, P>,
        unc: &Uncertainty<T, M, P>,
        x: &OutputState<T, M>,
        period: &PeriodReference<T, M>,
    ) -> Result<ControlOutput<T, M>, InputError> {
        self.controller.command(
            model,
            unc,
            x,
            &period.reference,
            self.tube.phi(),
            &period.alpha,
        )
    }
    /// Steps 2–4 over a period of `h` seconds after `command` was computed at `x` and
    /// `u_applied` held by the plant (module docs; the same as `command.u` unless the command
    /// was rounded on its way). The tube moves to `t_k + h` only when every step succeeded.
    #[allow(clippy::too_many_arguments)]
    pub fn advance<const P: usize>(
        &mut self,
        model: &impl Model<T, M, P>,
        unc: &Uncertainty<T, M, P>,
        x: &OutputState<T, M>,
        period: &PeriodReference<T, M>,
        command: &ControlOutput<T, M>,
        u_applied: &SVector<T, M>,
        h: T,
    ) -> Result<PeriodReport<T, M>, InputError> {
        let gains = *self.controller.gains();
        let lambda = *gains.lambda();
        let report = monitor(x, &period.reference, &self.tube, &lambda);
        let w_bar = forcing_bound(model, unc, &gains, &period.bounds);
        let applied_offset = (model.input_matrix(x) * (u_applied - command.u)).abs();
        let held = HeldStep {
            x,
            reference: &period.reference,
            command,
            applied_offset: &applied_offset,
            bounds: &period.bounds,
            alpha_min: &period.alpha_min,
            h,
        };
        let excess = hold_excess(model, unc, &gains, &self.tube, &held, &w_bar)?;
        let forcing = w_bar + excess;
        let next =
            self.tube
                .propagate(h, &period.alpha_min, &period.alpha_min, &forcing, &lambda)?;
        self.tube = next;
        Ok(PeriodReport {
            monitor: report,
            forcing,
            excess,
            next,
        })
    }
}
