//! The plant side: the *true* dynamics of both reference systems in `f64`, integrated by
//! classical RK4. The equations are written here independently of the firmware's
//! [`firmware_core::model::Model`] implementations, so that a slip in the controller's model
//! shows up as a tube violation instead of being mirrored by the simulator.

use firmware_core::model::OutputState;
use nalgebra::{SMatrix, SVector};

/// True dynamics `ÿ = f(x, u, d)` of a relative-degree-2 plant with `M` outputs.
pub trait Plant<const M: usize>: Sync {
    /// Output acceleration for state `x`, applied input `u` and disturbance `d`.
    fn accel(
        &self,
        x: &OutputState<f64, M>,
        u: &SVector<f64, M>,
        d: &SVector<f64, M>,
    ) -> SVector<f64, M>;
}

/// `r̈ = g − C_d ‖ṙ‖ ṙ + (I + B̃) u + d` (thesis 4.1), in `M` position outputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DragPlant<const M: usize> {
    /// True drag coefficient.
    pub drag: f64,
    /// Gravity.
    pub gravity: SVector<f64, M>,
    /// True input gain `I + B̃`.
    pub input_gain: SMatrix<f64, M, M>,
}

/// The thesis's vehicle, `r ∈ R³`.
pub type Drag3dPlant = DragPlant<3>;

impl<const M: usize> Plant<M> for DragPlant<M> {
    fn accel(
        &self,
        x: &OutputState<f64, M>,
        u: &SVector<f64, M>,
        d: &SVector<f64, M>,
    ) -> SVector<f64, M> {
        let v = x.ydot;
        self.gravity - v * (self.drag * v.norm()) + self.input_gain * u + d
    }
}

/// `φ̈ = a1 φ + a2 φ̇ + a3 |φ| φ̇ + a4 |φ̇| φ̇ + (1 + b̃) u + d` (thesis 4.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WingRockPlant {
    /// True coefficients `a1..a4`.
    pub coefficients: [f64; 4],
    /// True input gain `1 + b̃`.
    pub input_gain: f64,
}

impl Plant<1> for WingRockPlant {
    fn accel(
        &self,
        x: &OutputState<f64, 1>,
        u: &SVector<f64, 1>,
        d: &SVector<f64, 1>,
    ) -> SVector<f64, 1> {
        let (p, r) = (x.y.x, x.ydot.x);
        let [a1, a2, a3, a4] = self.coefficients;
        SVector::<f64, 1>::new(
            a1 * p + a2 * r + a3 * p.abs() * r + a4 * r.abs() * r + self.input_gain * u.x + d.x,
        )
    }
}

/// One classical RK4 step of length `h` from `(t, x)` with `u` held (zero-order hold) and
/// the disturbance evaluated at every stage through `disturbance(t, x)`.
pub fn rk4_step<const M: usize>(
    plant: &impl Plant<M>,
    t: f64,
    x: &OutputState<f64, M>,
    u: &SVector<f64, M>,
    h: f64,
    disturbance: &mut impl FnMut(f64, &OutputState<f64, M>) -> SVector<f64, M>,
) -> OutputState<f64, M> {
    let mut deriv = |t: f64, s: &OutputState<f64, M>| {
        let d = disturbance(t, s);
        (s.ydot, plant.accel(s, u, &d))
    };
    let shift = |s: &OutputState<f64, M>, k: &(SVector<f64, M>, SVector<f64, M>), c: f64| {
        OutputState::new(s.y + k.0 * c, s.ydot + k.1 * c)
    };
    let k1 = deriv(t, x);
    let k2 = deriv(t + h / 2.0, &shift(x, &k1, h / 2.0));
    let k3 = deriv(t + h / 2.0, &shift(x, &k2, h / 2.0));
    let k4 = deriv(t + h, &shift(x, &k3, h));
    OutputState::new(
        x.y + (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * (h / 6.0),
        x.ydot + (k1.1 + (k2.1 + k3.1) * 2.0 + k4.1) * (h / 6.0),
    )
}

/// One control period of length `h` under a zero-order hold — the stepper of both the
/// closed-loop runner and the host-in-the-loop runner: `substeps` RK4 steps
/// ([`rk4_step`]) of `h/substeps` from `(t, x)` with `u` held, the disturbance through
/// `disturbance(t, x)` at every stage; `after(j, x)` sees the state after sub-step `j`
/// (the fine grid, `j + 1` sub-steps into the period). Returns the state at `t + h`.
#[allow(clippy::too_many_arguments)]
pub fn hold_period<const M: usize>(
    plant: &impl Plant<M>,
    t: f64,
    x: &OutputState<f64, M>,
    u: &SVector<f64, M>,
    h: f64,
    substeps: usize,
    disturbance: &mut impl FnMut(f64, &OutputState<f64, M>) -> SVector<f64, M>,
    after: &mut impl FnMut(usize, &OutputState<f64, M>),
) -> OutputState<f64, M> {
    let substeps = substeps.max(1);
    let hs = h / substeps as f64;
    let mut x = *x;
    for j in 0..substeps {
        let ts = t + j as f64 * hs;
        x = rk4_step(plant, ts, &x, u, hs, disturbance);
        after(j, &x);
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_integrates_a_constant_acceleration_exactly() {
        let plant = Drag3dPlant {
            drag: 0.0,
            gravity: SVector::<f64, 3>::new(0.0, 0.0, -9.8),
            input_gain: SMatrix::identity(),
        };
        let x0 = OutputState::new(SVector::zeros(), SVector::<f64, 3>::new(1.0, 0.0, 0.0));
        let x1 = rk4_step(&plant, 0.0, &x0, &SVector::zeros(), 0.5, &mut |_, _| {
            SVector::zeros()
        });
        assert!((x1.y.z - (-0.5 * 9.8 * 0.25)).abs() < 1e-12);
        assert!((x1.y.x - 0.5).abs() < 1e-12);
    }
}
