//! Deterministic workloads of the firmware kernels, shared by the host benchmarks
//! (`harness/benches`) and the on-target instruction counts (`firmware/src/bin/measure.rs`),
//! so both measure the same thing: one controller evaluation per model, and an SMID update
//! from a full window of cutting slabs (wing rock `p = 4`, drag `p = 1`, `W = 32`), and a
//! drag node flying a straight plan (segments, measurements, the node itself).

use crate::boundary_layer::SlidingGains;
use crate::model::{OutputState, ParamBox, Uncertainty};
use crate::models::{Drag3d, WingRock};
use crate::node::{Node, NodeConfig, Outbox};
use crate::protocol::{
    values, Frame, Knot, Measurement, Message, ModelUpdate, PlanSegment, KNOTS_PER_SEGMENT,
};
use crate::reference::Reference;
use crate::smid::{Sample, Smid};
use crate::{InputError, Real};
use nalgebra::{SVector, Vector1, Vector3};

/// SMID window of the workloads.
pub const WINDOW: usize = 32;

/// Everything one controller evaluation needs.
#[derive(Clone, Copy, Debug)]
pub struct ControlCase<T: Real, const M: usize, const P: usize> {
    /// Uncertainty.
    pub unc: Uncertainty<T, M, P>,
    /// Gains.
    pub gains: SlidingGains<T, M>,
    /// State.
    pub x: OutputState<T, M>,
    /// Reference.
    pub r: Reference<T, M>,
    /// `Φ`.
    pub phi: SVector<T, M>,
    /// `α`.
    pub alpha: SVector<T, M>,
}

/// Table 4.3's wing-rock box (rounded outward to `T`, as the preset's).
pub fn wing_rock_box<T: Real>() -> Result<ParamBox<T, 4>, InputError> {
    Ok(crate::presets::wing_rock_adtmpc::<T>(0.0)?.prior.theta)
}

/// A wing-rock controller evaluation near the reference.
pub fn wing_rock_control<T: Real>() -> Result<ControlCase<T, 1, 4>, InputError> {
    Ok(ControlCase {
        unc: Uncertainty::new(wing_rock_box()?, Vector1::new(T::one()))?,
        gains: SlidingGains::new(Vector1::new(T::lit(2.0)), Vector1::new(T::lit(0.1)))?,
        x: OutputState::new(Vector1::new(T::lit(0.31)), Vector1::new(T::lit(0.42))),
        r: Reference::new(
            Vector1::new(T::lit(0.3)),
            Vector1::new(T::lit(0.4)),
            Vector1::new(T::lit(-1.0)),
        ),
        phi: Vector1::new(T::lit(0.2)),
        alpha: Vector1::new(T::lit(6.0)),
    })
}

/// A drag controller evaluation near the reference (`C_d ∈ [0, 0.2]`, Table 4.1).
pub fn drag_control<T: Real>() -> Result<ControlCase<T, 3, 1>, InputError> {
    let theta = ParamBox::new(Vector1::new(T::zero()), Vector1::new(T::lit(0.2)))?;
    Ok(ControlCase {
        unc: Uncertainty::new(theta, Vector3::repeat(T::lit(0.5)))?,
        gains: SlidingGains::new(Vector3::repeat(T::lit(2.0)), Vector3::repeat(T::lit(0.1)))?,
        x: OutputState::new(
            Vector3::new(T::lit(0.1), T::lit(5.0), T::lit(1.0)),
            Vector3::new(T::lit(0.2), T::lit(1.9), T::zero()),
        ),
        r: Reference::new(
            Vector3::new(T::zero(), T::lit(5.1), T::one()),
            Vector3::new(T::zero(), T::lit(2.0), T::zero()),
            Vector3::new(T::lit(0.3), T::zero(), T::zero()),
        ),
        phi: Vector3::repeat(T::lit(0.3)),
        alpha: Vector3::repeat(T::lit(2.0)),
    })
}

/// A window of 32 wing-rock samples along a roll oscillation with the disturbance at `±D`
/// (truth `a = [−31.2, 1.71, −6.1, 0.093]`, noise bound 0.1).
pub fn wing_rock_window<T: Real>() -> Result<Smid<T, 1, 4, WINDOW>, InputError> {
    let truth = [-31.2, 1.71, -6.1, 0.093];
    let b = wing_rock_box::<T>()?;
    let unc = Uncertainty::new(b, Vector1::new(T::one()))?;
    let mut smid = Smid::new(b, Vector1::new(T::lit(0.1)))?;
    for k in 0..WINDOW {
        let t = k as f64 * 0.05;
        let (p, r) = (0.5 * libm::sin(2.0 * t), libm::cos(2.0 * t));
        let u = 5.0 * libm::sin(3.0 * t);
        let d = if libm::sin(2.0 * t) > 0.0 { 1.0 } else { -1.0 };
        let a =
            truth[0] * p + truth[1] * r + truth[2] * p.abs() * r + truth[3] * r.abs() * r + u + d;
        let x = OutputState::new(Vector1::new(T::lit(p)), Vector1::new(T::lit(r)));
        let sample = Sample {
            x,
            u: Vector1::new(T::lit(u)),
            accel: Vector1::new(T::lit(a)),
        };
        smid.push(&WingRock, &unc, &sample)?;
    }
    Ok(smid)
}

/// A window of 32 drag samples along a planar sweep with the disturbance at `±D`
/// (truth `C_d = 0.15`, prior `[0, 0.5]`, noise bound 0.05).
pub fn drag_window<T: Real>() -> Result<Smid<T, 3, 1, WINDOW>, InputError> {
    let model = crate::presets::drag3d_model::<T>();
    let b = ParamBox::new(Vector1::new(T::zero()), Vector1::new(T::lit(0.5)))?;
    let unc = Uncertainty::new(b, Vector3::repeat(T::lit(0.5)))?;
    let mut smid = Smid::new(b, Vector3::repeat(T::lit(0.05)))?;
    for k in 0..WINDOW {
        let t = k as f64 * 0.05;
        let v = Vector3::new(
            0.3 * libm::cos(t),
            2.0 * libm::cos(t / 3.0),
            0.1 * libm::sin(2.0 * t),
        );
        let u = Vector3::new(0.2, -0.3 * libm::sin(t), 9.8);
        let d = if libm::sin(2.0 * t) > 0.0 { 0.5 } else { -0.5 };
        let g = Vector3::new(0.0, 0.0, -9.8);
        let a = g - v * (0.15 * v.norm()) + u + Vector3::repeat(d);
        let x = OutputState::new(Vector3::new(T::zero(), T::lit(t), T::one()), v.map(T::lit));
        let sample = Sample {
            x,
            u: u.map(T::lit),
            accel: a.map(T::lit),
        };
        smid.push(&model, &unc, &sample)?;
    }
    Ok(smid)
}

/// Plan id of [`straight_segment`].
pub const STRAIGHT_PLAN: u16 = 1;

/// Segment `index` of a straight drag plan: `y* = (0, t, 1)` m, `ẏ* = (0, 1, 0)` m/s,
/// `α = 2`, knots every 0.5 s; consecutive segments share their boundary knot.
pub fn straight_segment(index: u16) -> PlanSegment {
    PlanSegment {
        plan: STRAIGHT_PLAN,
        index,
        last: false,
        t0_us: 3_500_000 * u32::from(index),
        dt_us: 500_000,
        knots: (0..KNOTS_PER_SEGMENT)
            .map(|k| {
                let t = 0.5 * (7 * usize::from(index) + k) as f32;
                Knot {
                    y: values([0.0, t, 1.0]),
                    ydot: values([0.0, 1.0, 0.0]),
                    alpha: values([2.0, 2.0, 2.0]),
                }
            })
            .collect(),
    }
}

/// The measurement of a vehicle exactly on the straight plan at `t_us`.
pub fn straight_measurement(t_us: u32) -> Message {
    Message::Measurement(Measurement {
        t_us,
        y: values([0.0, t_us as f32 * 1e-6, 1.0]),
        ydot: values([0.0, 1.0, 0.0]),
        accel: values([0.0; 3]),
    })
}

/// The drag node of [`crate::presets::drag3d_adtmpc`] (window 32, 8 segments) holding the
/// straight plan's model and its first `segments` segments, with telemetry, SMID and the
/// link timeout off, so that a measurement exercises exactly the control path.
pub fn drag_node_on_straight_plan<T: Real>(
    segments: u16,
) -> Result<Node<T, Drag3d<T>, 3, 1, WINDOW, 8>, InputError> {
    let cfg = NodeConfig {
        telemetry_every: 0,
        smid_sample_every: 0,
        link_timeout_us: u32::MAX,
        ..crate::presets::drag3d_adtmpc(0.0)?
    };
    let mut node = Node::new(cfg, crate::presets::drag3d_model())?;
    let mut out = Outbox::new();
    let model = ModelUpdate {
        plan: STRAIGHT_PLAN,
        theta_lo: values([0.0]),
        theta_hi: values([0.5]),
        phi0: values([0.3; 3]),
        omega0: values([0.1; 3]),
    };
    let frames = core::iter::once(Message::ModelUpdate(model))
        .chain((0..segments).map(|i| Message::PlanSegment(straight_segment(i))));
    for (seq, message) in (0u16..).zip(frames) {
        out.clear();
        node.handle(
            crate::node::Channel::Host,
            &Frame { seq, message },
            &mut out,
        );
    }
    Ok(node)
}

/// The messages whose frame encode/decode is measured: a Measurement and a full
/// PlanSegment (the largest message).
pub fn frame_workloads() -> [(&'static str, Message); 2] {
    let measurement = Message::Measurement(Measurement {
        t_us: 123_456,
        y: values([0.1, 5.0, 1.0]),
        ydot: values([0.0, 1.2, -0.1]),
        accel: values([0.3, -9.8, 0.0]),
    });
    [
        ("measurement", measurement),
        ("plan_segment", Message::PlanSegment(straight_segment(2))),
    ]
}
