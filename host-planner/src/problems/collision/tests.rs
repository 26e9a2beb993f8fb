//! Unit tests of the collision problem's parts: the chord lemma, `ū_fb` against the
//! controller (with and without an uncertain input gain), the local tightening, the
//! exported tube maxima, the SCP's stop rules, the model-merit consistency, the polish and
//! the warm re-plans, the certificate's last knot.

use super::descent::Descent;
use super::families::obstacles::chord_clearance;
use super::families::{cost, tube};
use super::horizon::FreeTime;
use super::*;
use nalgebra::Vector3;

type V3 = Vector3<f64>;
use crate::scenario::shipped;

/// The SMID-shrunk `C_d` box of `adtmpc-min-time-shrunk.toml`, `[0.1, 0.2]`.
fn box_01_02() -> ParamBox<f64, 1> {
    ParamBox::new(Vector1::new(0.1), Vector1::new(0.2)).unwrap()
}

fn problem(name: &str) -> CollisionProblem {
    CollisionProblem::new(&shipped(name).into_collision().unwrap()).unwrap()
}

/// The chord lemma behind the obstacle rows' sag ([`chord_clearance`]): sampled chords
/// (fixed seed) whose ends are both at least `chord_clearance(ρ, L)` outside a circle
/// never come inside it, and chords with both ends at exactly that distance, symmetric
/// about a diameter, touch it (the bound is the least).
#[test]
fn a_chord_with_ends_outside_by_the_chord_clearance_stays_outside_the_circle() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(25);
    let nearest = |a: V3, b: V3| {
        // Least distance of the segment [a, b] to the origin.
        let d = b - a;
        let s = (-a.dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
        (a + d * s).norm()
    };
    let mut checked = 0;
    while checked < 20_000 {
        let rho = rng.random_range(0.5..2.0);
        let mut end = || {
            let ang: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let r: f64 = rng.random_range(0.0..0.6);
            V3::new(ang.cos(), ang.sin(), 0.0) * (rho + r * r)
        };
        let (a, b) = (end(), end());
        let l = (b - a).norm();
        let out = rho + chord_clearance(rho, l);
        if a.norm() < out || b.norm() < out {
            continue;
        }
        checked += 1;
        assert!(
            nearest(a, b) >= rho - 1e-12,
            "ρ {rho}, L {l}: {}",
            nearest(a, b)
        );
    }
    for (rho, l) in [(1.2_f64, 0.65_f64), (0.8, 0.3), (1.0, 3.0)] {
        let r = rho + chord_clearance(rho, l);
        let y = (r * r - l * l / 4.0).sqrt();
        let (a, b) = (V3::new(-l / 2.0, y, 0.0), V3::new(l / 2.0, y, 0.0));
        assert!((nearest(a, b) - rho).abs() < 1e-12);
    }
}

/// `ū_fb` bounds the controller's feedback: at sampled references (speeds 0–2.5 m/s,
/// axis-aligned and oblique, bandwidths and tubes over the scenario ranges) and states
/// inside the tube (`|ỹ| ≤ Ω`, `|s| ≤ Φ`, corners and interior), the boundary-layer
/// controller's command stays within `ū_fb` of the feedforward, with a known input gain and
/// with `Δ_B = 0.2` (the controller's `(I − Δ_B)⁻¹` gain); and with a known gain the
/// per-axis bound is never looser than the whole-vector drift bound added once (SPEC §4).
#[test]
fn the_feedback_bound_holds_for_commands_inside_the_tube() {
    use firmware_core::boundary_layer::BoundaryLayerController;
    use firmware_core::model::OutputState;
    use firmware_core::reference::Reference;
    let mut sc = shipped("collision-dtmpc.toml").into_collision().unwrap();
    for delta_b in [0.0, 0.2] {
        sc.input_gain_bound = delta_b;
        let p = CollisionProblem::new(&sc).unwrap();
        let ctrl = BoundaryLayerController::new(p.gains);
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut worst, mut checked) = (0.0f64, 0usize);
        for case in 0..400 {
            let mut v = V3::from_fn(|_, _| 2.0 * uniform() - 1.0);
            if case % 4 == 0 {
                v = V3::new(0.0, v.y, 0.0);
            }
            if case % 7 == 0 {
                v = V3::zeros();
            }
            let v = v * (2.5 * uniform() / v.norm().max(1.0));
            let a = V3::from_fn(|_, _| 4.0 * uniform() - 2.0);
            let phi = V3::from_fn(|_, _| 0.02 + 0.5 * uniform());
            let omega = V3::from_fn(|_, _| 0.01 + 0.3 * uniform());
            let alpha = V3::from_fn(|_, _| 0.5 + 3.5 * uniform());
            let y = V3::new(0.0, 5.0, 1.0);
            let r = Reference::new(y, v, a);
            let u_ff = p.command(&p.effort(&a, &y, &v));
            let bound = p.feedback_bound(&y, &v, &phi, &omega, &alpha);
            let (c_hat, c_tilde) = (p.unc.theta.estimate()[0], p.unc.theta.half_width()[0]);
            let lam = p.sc.lambda;
            let ev = phi + omega * lam;
            let (nv, ne) = (v.norm(), ev.norm());
            let rest = V3::from_fn(|i, _| {
                c_tilde * ((nv + ne) * ev[i] + ne * v[i].abs()) + lam * ev[i] + alpha[i] * phi[i]
            });
            assert!(
                delta_b > 0.0 || bound <= 2.0 * c_hat * (nv + ne) * ne + rest.norm() + 1e-12,
                "looser than the whole-vector bound"
            );
            for j in 0..40 {
                // Tube coordinates: corners for the first 8 samples, then the interior.
                let pick = |b: usize, w: f64, u: f64| {
                    if j < 8 {
                        if (j >> b) & 1 == 1 {
                            w
                        } else {
                            -w
                        }
                    } else {
                        w * (2.0 * u - 1.0)
                    }
                };
                let e = V3::from_fn(|i, _| pick(i, omega[i], uniform()));
                let s = V3::from_fn(|i, _| pick((i + 1) % 3, phi[i], uniform()));
                // s = ė + λ e  ⇒  ė = s − λ e.
                let x = OutputState::new(y + e, v + s - e * lam);
                let out = ctrl
                    .command(&p.model, &p.unc, &x, &r, &phi, &alpha)
                    .unwrap();
                let dev = (out.u - u_ff).norm();
                assert!(
                    dev <= bound * (1.0 + 1e-12),
                    "case {case}: feedback {dev} above the bound {bound}"
                );
                worst = worst.max(dev / bound);
                checked += 1;
            }
        }
        println!("Δ_B = {delta_b}: {checked} commands, largest feedback / ū_fb = {worst:.3}");
        assert!(
            worst > 0.5,
            "Δ_B = {delta_b}: ū_fb needlessly loose ({worst})"
        );
    }
}

/// A failed interval tightens its own two knots only, by 1.5× its excess plus 1 mm (a
/// knot between two failed intervals by the larger excess), and a second failure there
/// adds to the first.
#[test]
fn a_failed_certificate_tightens_only_the_knots_of_its_interval() {
    let ok = Margins {
        obstacle: 0.1,
        velocity: 0.1,
        actuator: 0.1,
        bandwidth: 0.1,
    };
    let mut intervals = vec![ok; 10];
    intervals[6].actuator = -0.02;
    intervals[9].velocity = -0.01;
    intervals[2].obstacle = -0.01;
    intervals[3].obstacle = -0.03;
    let mut t = Tightening::zero(11);
    assert!(t.tighten(&intervals));
    for k in 0..11 {
        let a = if k == 6 || k == 7 { 0.031 } else { 0.0 };
        let v = if k >= 9 { 0.016 } else { 0.0 };
        // Knot 3 sits between two failed intervals: the larger excess, once.
        let c = match k {
            2 => 0.016,
            3 | 4 => 0.046,
            _ => 0.0,
        };
        assert!(
            (t.actuator[k] - a).abs() < 1e-12,
            "knot {k}: {}",
            t.actuator[k]
        );
        assert!((t.speed[k] - v).abs() < 1e-12, "knot {k}: {}", t.speed[k]);
        assert!(
            (t.clearance[k] - c).abs() < 1e-12,
            "knot {k}: {}",
            t.clearance[k]
        );
    }
    assert!(t.tighten(&intervals));
    assert!((t.actuator[7] - 0.062).abs() < 1e-12);
    assert!(!t.tighten(&vec![ok; 10]));
}

/// The plan exports the certificate's interval maxima: each at least both neighbouring
/// knot values, the last row the last knot's, and `max_omega` is their largest.
#[test]
fn the_plan_exports_the_certified_interval_maxima() {
    let mut p = problem("collision-dtmpc.toml");
    let (plan, _) = p.solve(&ScpSettings::default());
    assert!(plan.certificate.certified);
    let mut rises = 0;
    for o in &plan.outputs {
        let n = o.phi.len();
        assert_eq!((o.phi_max.len(), o.omega_max.len()), (n, n));
        for k in 0..n - 1 {
            assert!(o.phi_max[k] >= o.phi[k].max(o.phi[k + 1]));
            assert!(o.omega_max[k] >= o.omega[k].max(o.omega[k + 1]));
            rises += usize::from(o.omega_max[k] > o.omega[k].max(o.omega[k + 1]));
        }
        assert_eq!(
            (o.phi_max[n - 1], o.omega_max[n - 1]),
            (o.phi[n - 1], o.omega[n - 1])
        );
    }
    let knot_max = plan
        .outputs
        .iter()
        .flat_map(|o| o.omega.iter())
        .fold(0.0, |a: f64, b| a.max(*b));
    let interval_max = plan
        .outputs
        .iter()
        .flat_map(|o| o.omega_max.iter())
        .fold(0.0, |a: f64, b| a.max(*b));
    assert_eq!(plan.max_omega(), interval_max.max(knot_max));
    println!("Ω rises between knots above both knot values on {rises} intervals; max {interval_max} vs knots {knot_max}");
}

/// The look-ahead stop keeps its promise: the subproblem linearised about the returned
/// plan — even with the largest trust region — predicts a merit gain within the cost
/// tolerance, so the solve it skipped would have stopped the SCP too.
#[test]
fn the_look_ahead_stop_leaves_no_more_than_the_tolerance_to_gain() {
    let mut p = problem("collision-dtmpc.toml");
    let settings = ScpSettings::default();
    let (plan, solved) = p.solve(&settings);
    assert_eq!(plan.status, PlanStatus::Solved);
    let it = solved.unwrap();
    let p = problem("collision-dtmpc.toml");
    let ev = p.evaluate(&it);
    let merit = ev.merit;
    // The next subproblem, even with the largest trust region.
    let sp = p.subproblem(&it, (&ev.phi, &ev.omega), settings.trust_region);
    let x = sp.solve_to(settings.solver_tolerance).unwrap().x;
    let gain = merit - cost::model_merit(&p, &p.layout(it.r.len()), &x, &it);
    println!("merit {merit}, the next model promises {gain}");
    assert!(gain <= settings.cost_tol * merit, "gain {gain} of {merit}");
}

/// Within a vanishing trust region the convex model can gain no more than first order
/// in the radius: its predicted merit must match the true merit (cost + penalised
/// violations of the re-propagated tube) at its own linearisation point, for an
/// iterate with violations (the straight line) and for the solution. The tolerance is
/// Clarabel's accuracy: its interior-point solution meets actuator slacks of ~1e-4 only
/// to ~1e-5 each (2.4e-4 of the merit in all, measured); a row stated differently from
/// `node_violations` shows up at the percent level.
#[test]
fn the_convex_model_matches_the_true_merit_at_its_linearisation_point() {
    let mut p = problem("collision-dtmpc.toml");
    let guess = p.initial_guess();
    let (_, solved) = p.solve(&ScpSettings::default());
    let p = problem("collision-dtmpc.toml");
    for (name, it) in [("initial guess", guess), ("solution", solved.unwrap())] {
        let (phi, omega) = tube::propagate(&p, &it);
        let truth = cost::cost(&p, &it) + PENALTY * p.evaluate(&it).violation;
        let sp = p.subproblem(&it, (&phi, &omega), 1e-7);
        let x = sp.solve_to(1e-9).unwrap().x;
        let model = cost::model_merit(&p, &p.layout(it.r.len()), &x, &it);
        assert!(
            (model - truth).abs() <= 1e-3 * truth,
            "{name}: model {model} against true merit {truth}"
        );
    }
}

/// The polish is skipped only when it would not have stepped: for the minimum-time plans
/// of both shipped boxes and a warm re-plan, `polish_would_stop` holds at the descent's
/// result, and the polish run anyway (a fresh solver, the horizon pinned) stops at its
/// first solve with the iterate unchanged, bit for bit.
#[test]
fn a_skipped_polish_would_have_stopped_without_a_step() {
    let settings = ScpSettings::default();
    let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
    let flown = minimum_time(CollisionProblem::new(&sc).unwrap(), &settings).unwrap();
    let shrunk = shipped("adtmpc-min-time-shrunk.toml")
        .into_collision()
        .unwrap();
    let replan = adaptive_replan(&flown, 4, box_01_02(), &settings).unwrap();
    for m in [
        minimum_time(CollisionProblem::new(&shrunk).unwrap(), &settings).unwrap(),
        flown,
        replan,
    ] {
        let it = m.iterate.clone().unwrap();
        let mut p = m.problem;
        let ft = p.free_time.unwrap();
        assert!(p.polish_would_stop(&it, ft, &settings));
        p.free_time = Some(FreeTime {
            dt_lo: it.dt,
            dt_hi: it.dt,
            ..ft
        });
        let mut polished = it.clone();
        let mut st = Descent {
            rho: settings.trust_region,
            on_rows: true,
        };
        let mut iterations = 0;
        let converged = p.descend(
            &mut polished,
            &mut iterations,
            &mut st,
            &settings,
            &mut SolverCache::default(),
            false,
        );
        assert_eq!(converged, Ok(true));
        assert_eq!(iterations, 1);
        assert_eq!((polished.r, polished.v, polished.a), (it.r, it.v, it.a));
        assert_eq!(polished.dt.to_bits(), it.dt.to_bits());
    }
}

/// A warm re-plan starts on its subproblem's rows (the rest of the flown plan meets the
/// dynamics and the fixed first acceleration and bandwidth), so its first rejected step
/// is line-searched; the straight line of the same continued plan is not on them.
#[test]
fn the_rest_of_a_flown_plan_is_on_the_rows_of_its_replan() {
    let settings = ScpSettings::default();
    let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
    let flown = minimum_time(CollisionProblem::new(&sc).unwrap(), &settings).unwrap();
    let it = flown.iterate.as_ref().unwrap();
    let replan = adaptive_replan(&flown, 4, box_01_02(), &settings).unwrap();
    let mut p = replan.problem;
    assert!(p.on_rows(&it.from_knot(4)));
    assert!(!p.on_rows(&p.initial_guess()));
    // A first acceleration other than the fixed one is off the rows.
    let mut off = it.from_knot(4);
    off.a[0].x += 1e-3;
    assert!(!p.on_rows(&off));
    p.start = None;
    assert!(p.on_rows(&it.from_knot(4)));
}

/// A re-plan with a budget (`replan_iterations = 1`, the shipped ADTMPC scenario) takes
/// exactly one SCP iteration, reports the budget as its status, and is certified and no
/// longer than the rest of the flown plan (which is feasible for the smaller box); run to
/// convergence the same re-plan is at least as short, within the horizon tolerance.
#[test]
fn a_budgeted_replan_is_one_certified_iteration_no_longer_than_the_flown_rest() {
    let settings = ScpSettings::default();
    let sc = shipped("adtmpc-min-time.toml").into_collision().unwrap();
    assert_eq!(sc.minimum_time.unwrap().replan_iterations, Some(1));
    let flown = minimum_time(CollisionProblem::new(&sc).unwrap(), &settings).unwrap();
    let rest = flown.plan.t.last().unwrap() - flown.plan.t[4];
    let budgeted = adaptive_replan(&flown, 4, box_01_02(), &settings).unwrap();
    assert_eq!(budgeted.plan.scp_iterations, 1);
    assert_eq!(budgeted.plan.status, PlanStatus::IterationLimit);
    assert!(budgeted.plan.certificate.certified);
    let t_budgeted = budgeted.t_min_feasible.unwrap();
    assert!(t_budgeted <= rest, "{t_budgeted} > {rest}");
    let mut free = sc.clone();
    free.minimum_time.as_mut().unwrap().replan_iterations = None;
    let converging = minimum_time(CollisionProblem::new(&free).unwrap(), &settings).unwrap();
    let full = adaptive_replan(&converging, 4, box_01_02(), &settings).unwrap();
    assert_eq!(full.plan.status, PlanStatus::Solved);
    assert!(full.plan.scp_iterations > 1);
    let t_full = full.t_min_feasible.unwrap();
    let tolerance = sc.minimum_time.unwrap().tolerance;
    assert!(
        t_full <= t_budgeted + tolerance,
        "{t_full} against {t_budgeted}"
    );
    println!("rest {rest}, budgeted {t_budgeted}, converged {t_full}");
    // Refined on the same box from its next knot, again and again, the budgeted plans
    // arrive no later each time, and the SCP converges within its one iteration before
    // long: Solved (a descent that converged as the budget ran out is not left to a
    // polish that could not solve), so a host in the loop stops refining.
    let (mut plan, mut arrival) = (budgeted, flown.plan.t[4] + t_budgeted);
    let mut statuses = vec![];
    for _ in 0..8 {
        let start = arrival - plan.plan.t.last().unwrap() + plan.plan.t[1];
        plan = adaptive_replan(&plan, 1, box_01_02(), &settings).unwrap();
        assert!(plan.plan.certificate.certified && plan.plan.scp_iterations == 1);
        let next = start + plan.t_min_feasible.unwrap();
        assert!(next <= arrival + 1e-9, "{next} after {arrival}");
        arrival = next;
        statuses.push(plan.plan.status.clone());
        if plan.plan.status == PlanStatus::Solved {
            break;
        }
    }
    println!("refinements: {statuses:?}, arrival {arrival}");
    assert_eq!(statuses.last(), Some(&PlanStatus::Solved), "{statuses:?}");
}

/// The certificate checks the bandwidth's range at every knot, the last included (and its
/// rate on every interval): the shipped plan's bandwidth margin is the distance of its last
/// `α` to `α_lo` (below every interval's own), and a plan whose last `α` leaves the range —
/// by a little, within the rate limit of its neighbour — fails certification on the
/// bandwidth, as does one whose last step is too fast.
#[test]
fn the_certificate_checks_the_last_knots_bandwidth() {
    let mut p = problem("collision-dtmpc.toml");
    let (plan, it) = p.solve(&ScpSettings::default());
    assert!(plan.certificate.certified);
    let it = it.unwrap();
    let sc = p.scenario().clone();
    let last = it.alpha.len() - 1;
    let cert = p.certify(&it).unwrap();
    let to_range = |a: &V3| {
        a.iter()
            .map(|x| (x - sc.alpha_lo).min(sc.alpha_hi - x))
            .fold(f64::INFINITY, f64::min)
    };
    assert!(cert.margins.bandwidth <= to_range(&it.alpha[last]) + 1e-15);
    println!(
        "bandwidth margin {:.6}, last knot's range margin {:.6}",
        cert.margins.bandwidth,
        to_range(&it.alpha[last])
    );
    let mut low = it.clone();
    low.alpha[last] = V3::repeat(sc.alpha_lo - 1e-3);
    low.alpha[last - 1] = low.alpha[last - 1].map(|a| a.min(sc.alpha_lo + 1e-3));
    let cert = p.certify(&low).unwrap();
    assert!(cert.margins.bandwidth < 0.0, "{:?}", cert.margins);
    assert!(cert.intervals[last - 1].bandwidth < 0.0);
    assert!(!cert.margins.hold());
    let mut fast = it.clone();
    fast.alpha[last] = fast.alpha[last - 1] + V3::repeat(2.0 * sc.alpha_rate_max * it.dt);
    fast.alpha[last] = fast.alpha[last].map(|a| a.min(sc.alpha_hi));
    if (fast.alpha[last] - fast.alpha[last - 1]).abs().max() > sc.alpha_rate_max * it.dt {
        assert!(p.certify(&fast).unwrap().margins.bandwidth < 0.0);
    }
}

/// Issue 27 item 2, every output count and obstacle shape: a rail vehicle (one output, the
/// drag model on a line) that must stop short of a wall (an interval obstacle beyond its
/// goal), and the thesis's field with spheres instead of vertical cylinders: both plan,
/// certify and keep their tubes clear, on the sphere field in three dimensions.
#[test]
fn one_output_with_an_interval_and_three_with_spheres_plan_and_certify() {
    let mut sc = shipped("collision-dtmpc.toml").into_collision().unwrap();
    let spheres = sc.clone();
    sc.r0 = vec![0.0];
    sc.rf = vec![10.0];
    sc.v0 = vec![0.0];
    sc.vf = vec![0.0];
    sc.gravity = vec![0.0];
    sc.phi0 = vec![0.3];
    sc.omega0 = vec![0.1];
    sc.obstacles = vec![crate::scenario::Obstacle {
        center: vec![11.5],
        radius: 1.0,
        shape: None,
    }];
    let mut rail = CollisionProblem::<_, 1, 1>::drag(&sc).unwrap();
    let (plan, it) = rail.solve(&ScpSettings::default());
    assert!(
        plan.status.is_usable() && plan.certificate.certified,
        "{:?}",
        plan.status
    );
    let it = it.unwrap();
    let cert = rail.certify(&it).unwrap();
    assert!(cert.margins.obstacle >= 0.0);
    // The wall is at 10.5: the tube's edge stays short of it on the fine grid.
    let reach = (0..it.r.len())
        .map(|k| it.r[k][0] + plan.outputs[0].omega_max[k])
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(reach <= 10.5 + 1e-9, "{reach}");
    let (rail_iterations, rail_cost) = (plan.scp_iterations, plan.cost);
    let mut sc = spheres;
    for o in &mut sc.obstacles {
        o.shape = Some(vec![1.0, 1.0, 1.0]);
        o.center[2] = 1.0;
    }
    let mut field = CollisionProblem::new(&sc).unwrap();
    let (plan, it) = field.solve(&ScpSettings::default());
    assert!(
        plan.status.is_usable() && plan.certificate.certified,
        "{:?}",
        plan.status
    );
    let it = it.unwrap();
    for (k, r) in it.r.iter().enumerate() {
        for o in &sc.obstacles {
            let d = (r - V3::from_column_slice(&o.center)).norm() - o.radius;
            let om = V3::from_fn(|i, _| plan.outputs[i].omega[k]).norm();
            assert!(d >= om - 1e-9, "knot {k}: {d} < {om}");
        }
    }
    println!(
        "rail: {rail_iterations} SCP iterations, cost {rail_cost:.4}, reach {reach:.3}; spheres: {} iterations, cost {:.4}",
        plan.scp_iterations,
        plan.cost
    );
}
