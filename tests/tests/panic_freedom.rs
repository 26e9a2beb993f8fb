//! The firmware contract: any input — NaN, ±∞, zero or negative Φ and α, huge values —
//! gets an error or a status, never a panic and never a non-finite command.

use firmware_core::boundary_layer::{BoundaryLayerController, SlidingGains};
use firmware_core::lp::{DenseLp, LpSettings, Row};
use firmware_core::model::{OutputState, ParamBox, Uncertainty};
use firmware_core::models::{Drag3d, WingRock};
use firmware_core::reference::{Reference, ReferenceBounds};
use firmware_core::smid::{Sample, Smid};
use firmware_core::tube::{forcing_bound, TubeState};
use firmware_core::Real;
use nalgebra::{SMatrix, SVector, Vector1, Vector3, Vector4};
use proptest::prelude::*;

/// Drag controller on arbitrary box, state, reference, Φ, α, D and Δ_B: either an error, or
/// a finite command with `Φ > 0`, `α > 0`.
fn controller_case<T: Real>(v: &[f64]) -> Result<(), TestCaseError> {
    let c = |i: usize| T::lit(v[i]);
    let (Ok(theta), Ok(gains)) = (
        ParamBox::new(Vector1::new(c(0)), Vector1::new(c(1))),
        SlidingGains::new(Vector3::repeat(c(2)), Vector3::repeat(T::lit(0.1))),
    ) else {
        return Ok(());
    };
    let Ok(unc) =
        Uncertainty::with_input_gain(theta, Vector3::repeat(c(3)), SMatrix::identity() * c(4))
    else {
        return Ok(());
    };
    let x = OutputState::new(
        Vector3::new(c(5), c(6), c(7)),
        Vector3::new(c(8), c(9), c(10)),
    );
    let r = Reference::new(
        Vector3::new(c(11), T::zero(), T::one()),
        Vector3::new(c(12), T::zero(), T::zero()),
        Vector3::new(c(13), T::zero(), T::zero()),
    );
    let (phi, alpha) = (Vector3::repeat(c(14)), Vector3::repeat(c(15)));
    let ctrl = BoundaryLayerController::new(gains);
    if let Ok(out) = ctrl.command(
        &Drag3d::<T>::with_earth_gravity(),
        &unc,
        &x,
        &r,
        &phi,
        &alpha,
    ) {
        prop_assert!(out.u.iter().all(|u| u.is_finite()));
        prop_assert!(phi.iter().all(|p| *p > T::zero()) && alpha.iter().all(|a| *a > T::zero()));
    }
    Ok(())
}

/// Any f64, weighted towards the troublesome ones.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
        1 => Just(f64::MIN_POSITIVE),
        1 => any::<f64>(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: proptest::test_runner::RngSeed::Fixed(0xbad), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn controller_never_commands_non_finite_values(v in prop::collection::vec(wild(), 16)) {
        controller_case::<f64>(&v)?;
        controller_case::<f32>(&v)?;
    }

    #[test]
    fn tube_step_rejects_or_stays_finite(v in prop::collection::vec(wild(), 8)) {
        if let Ok(t) = TubeState::new(Vector1::new(v[0]), Vector1::new(v[1])) {
            if let Ok(n) = t.propagate(v[2], &Vector1::new(v[3]), &Vector1::new(v[4]), &Vector1::new(v[5]), &Vector1::new(v[6])) {
                prop_assert!(n.phi().x > 0.0 && n.phi().x.is_finite() && n.omega().x >= 0.0 && n.omega().x.is_finite());
            }
        }
        let r0 = Reference::new(Vector1::new(v[0]), Vector1::new(v[1]), Vector1::new(v[2]));
        let r1 = Reference::new(Vector1::new(v[3]), Vector1::new(v[4]), Vector1::new(v[5]));
        if let Ok(b) = ReferenceBounds::over_step(&r0, &r1, v[6], &Vector1::new(v[7])) {
            let th = ParamBox::from_center(Vector4::new(-32.7, 1.43, -5.48, 0.1), Vector4::new(2.5, 0.5, 1.2, 0.02)).unwrap();
            let unc = Uncertainty::new(th, Vector1::new(1.0)).unwrap();
            let g = SlidingGains::new(Vector1::new(2.0), Vector1::new(0.1)).unwrap();
            let _ = forcing_bound(&WingRock, &unc, &g, &b);
        }
    }

    #[test]
    fn smid_and_lp_never_panic(v in prop::collection::vec(wild(), 40)) {
        let th = ParamBox::from_center(Vector4::new(-32.7, 1.43, -5.48, 0.1), Vector4::new(2.5, 0.5, 1.2, 0.02)).unwrap();
        let unc = Uncertainty::new(th, Vector1::new(1.0)).unwrap();
        if let Ok(mut smid) = Smid::<f64, 1, 4, 4>::new(th, Vector1::new(v[0])) {
            for k in 0..8 {
                let s = Sample { x: OutputState::new(Vector1::new(v[1 + k]), Vector1::new(v[9 + k])), u: Vector1::new(v[17 + k]), accel: Vector1::new(v[25 + k]) };
                let before = *smid.theta();
                let _ = smid.push(&WingRock, &unc, &s);
                let _ = smid.update();
                prop_assert!(smid.theta().is_subset_of(&before));
            }
        }
        let mut lp: DenseLp<f64, 2, 8> = DenseLp::new();
        for k in 0..6 {
            let _ = lp.push(Row { normal: SVector::<f64, 2>::new(v[k], v[k + 6]), lower: v[k + 12], upper: v[k + 18] });
        }
        let (lo, hi) = (SVector::<f64, 2>::new(v[24], v[25]), SVector::<f64, 2>::new(v[26], v[27]));
        let _ = lp.solve(&SVector::<f64, 2>::new(v[30], v[31]), &lo, &hi, &LpSettings::for_type());
    }
}

mod node_inputs {
    use super::wild;
    use firmware_core::models::Drag3d;
    use firmware_core::node::{Channel, Node, NodeConfig, Outbox};
    use firmware_core::protocol::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn node() -> Node<f32, Drag3d<f32>, 3, 1, 8, 3> {
        let cfg = NodeConfig {
            smid_sample_every: 1,
            smid_update_every: 2,
            report_fraction: 0.1,
            telemetry_every: 2,
            link_timeout_us: 5000,
            ..firmware_core::presets::drag3d_adtmpc(0.1).unwrap()
        };
        Node::new(cfg, Drag3d::new(Vector3::new(0.0, 0.0, -9.8))).unwrap()
    }

    fn f(v: &[f64], n: usize) -> heapless::Vec<f32, 3> {
        values(v.iter().take(n).map(|x| *x as f32))
    }

    /// One message built from a kind, two small integers and wild numbers. Vector lengths
    /// vary (1–3) so wrong dimensions are exercised too; `α` is sometimes kept in range so
    /// that segments get stored and the node really flies them.
    fn message(kind: u8, a: u16, b: u16, v: &[f64]) -> Message {
        let n = 1 + (a as usize % 3);
        let len = if a.is_multiple_of(5) { n } else { 3 };
        match kind % 4 {
            0 => Message::ModelUpdate(ModelUpdate {
                plan: a % 3,
                theta_lo: values([v[0] as f32]),
                theta_hi: values([v[1] as f32]),
                phi0: f(&v[2..], len),
                omega0: f(&v[5..], len),
            }),
            1 => Message::PlanSegment(PlanSegment {
                plan: a % 3,
                index: b % 4,
                last: b.is_multiple_of(7),
                t0_us: u32::from(b) * 1000,
                dt_us: 1 + u32::from(a) * 97,
                knots: (0..2 + (b as usize % 7))
                    .map(|k| Knot {
                        y: f(&v[k % 6..], len),
                        ydot: f(&v[(k + 3) % 6..], len),
                        alpha: if b.is_multiple_of(2) {
                            values([2.0f32; 3])
                        } else {
                            f(&v[6..], len)
                        },
                    })
                    .collect(),
            }),
            2 => Message::Measurement(Measurement {
                t_us: u32::from(b) * 2000,
                y: f(&v[0..], len),
                ydot: f(&v[3..], len),
                accel: f(&v[6..], len),
            }),
            _ => Message::Hello(Hello {
                model: ModelKind::WingRock,
                model_id: 0,
                outputs: 0,
                params: 0,
                segment_capacity: 0,
                control_period_us: u32::from(a),
            }),
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1000, rng_seed: proptest::test_runner::RngSeed::Fixed(0xfeed), failure_persistence: None, ..ProptestConfig::default() })]

        /// Any sequence of messages: no panic, every measurement answered first by a finite
        /// command, and everything the node sends encodes into a frame.
        #[test]
        fn node_answers_every_measurement_with_a_finite_command(
            script in prop::collection::vec((any::<u8>(), any::<u16>(), any::<u16>(), prop::collection::vec(wild(), 9)), 1..60)
        ) {
            let mut n = node();
            for (seq, (kind, a, b, v)) in script.iter().enumerate() {
                let msg = message(*kind, *a, *b, v);
                let is_measurement = matches!(msg, Message::Measurement(_));
                // Measurements on the bus (and, one in seven, on the host link, where they
                // must be refused); everything else on the host link, one in five on the bus.
                let channel = match (is_measurement, seq % 7 == 3, seq % 5 == 2) {
                    (true, false, _) | (false, _, true) => Channel::Bus,
                    _ => Channel::Host,
                };
                let before = n.faults().tube_exits;
                let mut out = Outbox::new();
                n.handle(channel, &Frame { seq: seq as u16, message: msg }, &mut out);
                if is_measurement && channel == Channel::Bus {
                    match out.first() {
                        Some(Message::Command(c)) => prop_assert!(c.u.iter().all(|u| u.is_finite())),
                        other => prop_assert!(false, "no command: {:?}", other),
                    }
                } else {
                    prop_assert!(!out.iter().any(|m| matches!(m, Message::Command(_))), "a command without a bus measurement");
                }
                let mut rest = Outbox::new();
                n.finish_period(&mut rest);
                n.identify(&mut rest);
                prop_assert!(n.faults().tube_exits >= before);
                for m in out.iter().chain(rest.iter()) {
                    let mut buf = [0u8; MAX_FRAME];
                    prop_assert!(encode_frame(0, m, &mut buf).is_ok());
                }
                prop_assert_eq!(n.faults().messages_dropped, 0);
            }
        }
    }
}
