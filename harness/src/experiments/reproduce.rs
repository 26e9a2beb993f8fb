//! `harness reproduce ID|all`: every thesis figure and table this project reproduces, each
//! written to an output folder as figure (SVG + PNG, [`crate::report::plots`]), CSV of the plotted
//! data and JSON of the numbers, with the thesis's value beside ours where it gives one.
//!
//! The host-in-the-loop runs (Figs. 6-1, 6-2, 6-8, 6-9, 6-10, 6-11, Table 6.4) and the
//! identification runs (Figs. 6-3 to 6-7, Table 6.2) are computed once per invocation and
//! shared by the items that use them.

use crate::experiments::{identification, table_4_2, tube_traces, Identification, NoiseRow};
use crate::hil::missions::{scenario_hil, HilOptions, MissionRun, NodeSite};
use crate::hil::HilSummary;
use crate::report::csvlog::write_table;
use crate::report::plots::{save, Band, Chart, Colouring, Line, Panel, TopPanel, TopView, PALETTE};
use crate::Error;
use host_planner::plan::Plan;
use host_planner::problems::wing_rock::WingRockProblem;
use host_planner::scenario::Scenario;
use host_planner::scp::ScpSettings;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Seed of the host-in-the-loop runs (disturbance phases, sensor noise).
pub const HIL_SEED: u64 = 3;

/// Thesis Table 6.4 (wing-rock width reductions of `a1..a4`, percent).
pub const TABLE_6_4_THESIS: [f64; 4] = [98.7, 39.6, 71.3, 0.0];

/// Thesis Fig. 6-11: the factor by which ADTMPC's re-optimised bandwidth is lower.
pub const FIG_6_11_THESIS_FACTOR: f64 = 2.12;

/// Where and how much to reproduce; caches the runs shared by several items.
pub struct Context {
    /// Output folder.
    pub out: PathBuf,
    /// Monte Carlo runs (Table 4.2; Fig. 4-2 flies at most 50 of them).
    pub runs: usize,
    /// Monte Carlo seed (run `i` uses ChaCha8 stream `i`).
    pub seed: u64,
    /// The folder of the scenario files.
    pub scenarios: PathBuf,
    collision_quiet: Option<MissionRun>,
    collision_noisy: Option<MissionRun>,
    wing_rock: Option<MissionRun>,
    identification: Option<Vec<Identification>>,
}

/// What one item produced.
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// The numbers (also written as `ID.json`).
    pub summary: Value,
    /// Every guarantee held (no tube violation, truth inside every box, plans certified).
    pub ok: bool,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl Context {
    /// A context writing to `out` with the repository's scenario files.
    pub fn new(out: &Path, runs: usize, seed: u64) -> Self {
        Self {
            out: out.to_path_buf(),
            runs,
            seed,
            scenarios: Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios"),
            collision_quiet: None,
            collision_noisy: None,
            wing_rock: None,
            identification: None,
        }
    }

    fn scenario(&self, file: &str) -> Result<Scenario, Error> {
        Ok(Scenario::load(&self.scenarios.join(file))?)
    }

    fn collision(&self, file: &str) -> Result<host_planner::scenario::CollisionScenario, Error> {
        self.scenario(file)?
            .into_collision()
            .ok_or_else(|| Error::Invalid(format!("{file} has no [collision]")))
    }

    fn hil(&self, file: &str, noise_over_d: f64) -> Result<MissionRun, Error> {
        let opts = HilOptions {
            noise_over_d,
            seed: HIL_SEED,
            faults: Default::default(),
            record_trace: true,
            clock: crate::hil::Clock::LockStep,
        };
        scenario_hil(&self.scenario(file)?, &opts, NodeSite::InProcess, |_| {})
    }

    /// ADTMPC collision, host in the loop, `N = 0` (Figs. 6-1, 6-2).
    fn collision_quiet(&mut self) -> Result<&MissionRun, Error> {
        if self.collision_quiet.is_none() {
            self.collision_quiet = Some(self.hil("adtmpc-min-time.toml", 0.0)?);
        }
        self.collision_quiet
            .as_ref()
            .ok_or(Error::Invalid("a run that was just made is missing".into()))
    }

    /// ADTMPC collision, host in the loop, `N = D` (Fig. 6-8, as in the thesis).
    fn collision_noisy(&mut self) -> Result<&MissionRun, Error> {
        if self.collision_noisy.is_none() {
            self.collision_noisy = Some(self.hil("adtmpc-min-time.toml", 1.0)?);
        }
        self.collision_noisy
            .as_ref()
            .ok_or(Error::Invalid("a run that was just made is missing".into()))
    }

    /// ADTMPC wing rock, host in the loop, `N = 0` (Figs. 6-9 to 6-11, Table 6.4).
    fn wing_rock(&mut self) -> Result<&MissionRun, Error> {
        if self.wing_rock.is_none() {
            self.wing_rock = Some(self.hil("wing-rock-dtmpc.toml", 0.0)?);
        }
        self.wing_rock
            .as_ref()
            .ok_or(Error::Invalid("a run that was just made is missing".into()))
    }

    /// The initial ADTMPC plan tracked at each noise level (Figs. 6-3 to 6-7, Table 6.2).
    fn identification(&mut self) -> Result<&[Identification], Error> {
        if self.identification.is_none() {
            let sc = self.collision("adtmpc-min-time.toml")?;
            self.identification = Some(identification(&sc, HIL_SEED)?);
        }
        self.identification
            .as_deref()
            .ok_or(Error::Invalid("a run that was just made is missing".into()))
    }

    fn path(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }

    fn write_json(&self, id: &str, v: &Value) -> Result<PathBuf, Error> {
        let p = self.path(&format!("{id}.json"));
        std::fs::write(&p, v.to_string()).map_err(|e| Error::file(&p, e))?;
        Ok(p)
    }
}

fn usable(p: &Plan) -> bool {
    p.status.is_usable() && p.certificate.certified
}

/// `(x, y)` pairs of a series.
fn xy(t: &[f64], v: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
    t.iter().copied().zip(v).collect()
}

/// Every `step`-th element.
fn thin<T: Clone>(v: &[T], step: usize) -> Vec<T> {
    v.iter().step_by(step.max(1)).cloned().collect()
}

/// How an item is made: from the context, its id and the sink of human-readable lines.
type Make = fn(&mut Context, &str, &mut dyn FnMut(&str)) -> Result<Outcome, Error>;

/// Every item, in thesis order, with how it is made: the one registry of ids.
const ITEMS: [(&str, Make); 20] = [
    ("fig-4-1", |ctx, id, say| {
        collision_plan_figure(
            ctx,
            id,
            "collision-dtmpc.toml",
            Colouring::Bandwidth,
            "Fig. 4-1: DTMPC, optimised bandwidth",
            say,
        )
    }),
    ("fig-4-2", |ctx, _, say| fig_4_2(ctx, say)),
    ("fig-4-3", |ctx, _, say| fig_4_3(ctx, say)),
    ("fig-4-4", |ctx, id, say| {
        collision_plan_figure(
            ctx,
            id,
            "collision-fixed-alpha.toml",
            Colouring::Speed,
            "Fig. 4-4: alpha fixed, state-dependent uncertainty, minimum time",
            say,
        )
    }),
    ("table-4.2", |ctx, _, say| table_4_2_item(ctx, say)),
    ("fig-4-7", |ctx, _, say| fig_4_7(ctx, say)),
    ("fig-4-8", |ctx, _, say| fig_4_8(ctx, say)),
    ("fig-6-1", |ctx, id, say| {
        let title = "Fig. 6-1: sinusoidal disturbance on the drag system (host in the loop)";
        let run = ctx.collision_quiet()?.summary.clone();
        disturbance_figure(ctx, id, &run, &["x", "y", "z"], "d (m/s²)", title, say)
    }),
    ("fig-6-2", |ctx, id, say| {
        let run = ctx.collision_quiet()?.clone();
        adaptive_collision_figure(ctx, id, &run, &noise_label(0.0), say)
    }),
    ("fig-6-3", identification_figure),
    ("fig-6-4", identification_figure),
    ("fig-6-5", identification_figure),
    ("fig-6-6", identification_figure),
    ("fig-6-7", identification_figure),
    ("table-6.2", |ctx, _, say| table_6_2_item(ctx, say)),
    ("fig-6-8", |ctx, id, say| {
        let run = ctx.collision_noisy()?.clone();
        adaptive_collision_figure(ctx, id, &run, &noise_label(1.0), say)
    }),
    ("fig-6-9", |ctx, id, say| {
        let title = "Fig. 6-9: sinusoidal disturbance on wing rock (host in the loop)";
        let run = ctx.wing_rock()?.summary.clone();
        disturbance_figure(ctx, id, &run, &["roll"], "d (rad/s²)", title, say)
    }),
    ("fig-6-10", |ctx, _, say| fig_6_10(ctx, say)),
    ("fig-6-11", |ctx, _, say| fig_6_11(ctx, say)),
    ("table-6.4", |ctx, _, say| table_6_4_item(ctx, say)),
];

/// Every item's id, in thesis order.
pub fn ids() -> impl Iterator<Item = &'static str> {
    ITEMS.iter().map(|(id, _)| *id)
}

/// Regenerates item `id` (one of [`ids`]) into `ctx.out`; `say` gets the human-readable
/// lines.
pub fn reproduce(ctx: &mut Context, id: &str, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let Some((_, make)) = ITEMS.iter().find(|(i, _)| *i == id) else {
        return Err(Error::Invalid(format!(
            "unknown id {id:?}; known: {} (or all)",
            ids().collect::<Vec<_>>().join(", ")
        )));
    };
    std::fs::create_dir_all(&ctx.out).map_err(|e| Error::file(&ctx.out, e))?;
    let mut o = make(ctx, id, say)?;
    o.files.push(ctx.write_json(id, &o.summary)?);
    say(&format!(
        "  wrote {}",
        o.files
            .iter()
            .map(|f| f.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    ));
    Ok(o)
}

/// Figs. 4-1 and 4-4: one certified collision plan, top view.
fn collision_plan_figure(
    ctx: &mut Context,
    id: &str,
    file: &str,
    colouring: Colouring,
    title: &str,
    say: &mut dyn FnMut(&str),
) -> Result<Outcome, Error> {
    let sc = ctx.scenario(file)?;
    let c = sc
        .collision()
        .ok_or(Error::Invalid("no [collision]".into()))?;
    let planned = host_planner::planning::plan_scenario(&sc, &ScpSettings::default(), |_| {})?;
    if !planned.certified() {
        return Err(Error::no_certified_plan(
            &format!("plan of {file}"),
            &planned.plan.status,
        ));
    }
    let plan = &planned.plan;
    let mut files =
        crate::report::plots::plan_top_view(plan, &c.obstacles, colouring, title, &ctx.path(id))?;
    let csv = ctx.path(&format!("{id}.csv"));
    crate::report::csvlog::write_plan(&csv, plan)?;
    files.push(csv);
    let px = planned.proximity;
    say(&format!(
        "{title}: t_f {:.2} s, mean alpha {:.3}, max Omega {:.3} m",
        plan.t.last().copied().unwrap_or(0.0),
        plan.mean_alpha(),
        plan.max_omega()
    ));
    if let Some(px) = px {
        say(&format!(
            "  within 1 m of obstacles / open: mean planar alpha {:.3} / {:.3}, speed {:.3} / {:.3} m/s",
            px.mean_alpha_near, px.mean_alpha_open, px.mean_speed_near, px.mean_speed_open
        ));
    }
    // The gap (the first two obstacles side by side, as in SPEC §8): speed through its
    // extent in y versus elsewhere (Fig. 4-4's claim).
    let gap = match c.obstacles.as_slice() {
        [a, b, ..] if a.center[1] == b.center[1] && plan.outputs.len() >= 2 => {
            let (mut through, mut rest) = (Vec::new(), Vec::new());
            for k in 0..plan.t.len() {
                let v = plan.outputs[0].ydot[k].hypot(plan.outputs[1].ydot[k]);
                if (plan.outputs[1].y[k] - a.center[1]).abs() <= a.radius.max(b.radius) {
                    through.push(v);
                } else {
                    rest.push(v);
                }
            }
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            Some((mean(&through), mean(&rest)))
        }
        _ => None,
    };
    if let Some((g, r)) = gap {
        say(&format!(
            "  through the gap / elsewhere: mean speed {g:.3} / {r:.3} m/s"
        ));
    }
    Ok(Outcome {
        summary: json!({
            "mean_speed_gap": gap.map(|g| g.0), "mean_speed_outside_gap": gap.map(|g| g.1),
            "scenario": sc.name, "t_final": plan.t.last(), "mean_alpha": plan.mean_alpha(),
            "max_omega": plan.max_omega(), "certified": plan.certificate.certified,
            "scp_iterations": plan.scp_iterations,
            "min_obstacle_margin": planned.min_obstacle_margin(&sc),
            "mean_alpha_near": px.map(|p| p.mean_alpha_near),
            "mean_alpha_open": px.map(|p| p.mean_alpha_open),
            "mean_speed_near": px.map(|p| p.mean_speed_near),
            "mean_speed_open": px.map(|p| p.mean_speed_open),
        }),
        ok: true,
        files,
    })
}

/// Fig. 4-2: closed-loop runs of the Fig. 4-1 plan inside the time-varying tube.
fn fig_4_2(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let sc = ctx.collision("collision-dtmpc.toml")?;
    let n = ctx.runs.clamp(1, 50);
    let traces = tube_traces(&sc, n, ctx.seed, 5)?;
    let axes = ["x", "y", "z"];
    let mut panels = Vec::new();
    let mut worst = 0.0f64;
    for (j, axis) in axes.iter().enumerate() {
        let mut p = Panel::new(
            &format!("tracking error {axis} − {axis}* of {n} runs and the tube ±Ω_{axis}"),
            "t (s)",
            &format!("{axis} − {axis}* (m)"),
        );
        if let Some(first) = traces.first() {
            p.bands.push(Band {
                label: "±Ω (firmware's sound tube)".into(),
                colour: PALETTE[1],
                points: first
                    .t
                    .iter()
                    .zip(&first.omega)
                    .map(|(t, o)| (*t, -o[j], o[j]))
                    .collect(),
            });
        }
        for tr in &traces {
            p.lines.push(Line::thin(
                PALETTE[0],
                xy(&tr.t, tr.error.iter().map(|e| e[j])),
            ));
            for (e, o) in tr.error.iter().zip(&tr.omega) {
                worst = worst.max(e[j].abs() / o[j].max(1e-300));
            }
        }
        panels.push(p);
    }
    let chart = Chart {
        title: format!(
            "Fig. 4-2: Monte Carlo runs of the Fig. 4-1 plan (random C_d, disturbances, initial errors; seed {})",
            ctx.seed
        ),
        panels,
    };
    let mut files = save(&chart, &ctx.path("fig-4-2"))?;
    let csv = ctx.path("fig-4-2.csv");
    let rows: Vec<Vec<f64>> = traces
        .iter()
        .flat_map(|tr| {
            tr.t.iter()
                .zip(&tr.error)
                .zip(&tr.omega)
                .map(|((t, e), o)| vec![tr.run as f64, *t, e[0], e[1], e[2], o[0], o[1], o[2]])
        })
        .collect();
    write_table(
        &csv,
        &[
            "run", "t", "ex", "ey", "ez", "omega_x", "omega_y", "omega_z",
        ],
        &rows,
    )?;
    files.push(csv);
    let violations: usize = traces.iter().map(|t| t.violations).sum();
    say(&format!(
        "Fig. 4-2: {n} runs, max |ỹ|/Ω at the logged points {worst:.3}, fine-grid tube violations {violations} (thesis: none)"
    ));
    Ok(Outcome {
        summary: json!({"runs": n, "seed": ctx.seed, "max_error_over_omega_logged": worst,
            "fine_grid_violations": violations,
            "disturbances": traces.iter().map(|t| t.disturbance.clone()).collect::<Vec<_>>()}),
        ok: violations == 0,
        files,
    })
}

/// Fig. 4-3: receding horizon with obstacles revealed on the way.
fn fig_4_3(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let sc = ctx.scenario("collision-receding.toml")?;
    let c = sc
        .collision()
        .ok_or(Error::Invalid("no [collision]".into()))?;
    let planned = host_planner::planning::plan_scenario(&sc, &ScpSettings::default(), |_| {})?;
    let letters = ["a", "b", "c", "d", "e", "f"];
    let panels: Vec<TopPanel> = planned
        .segments
        .iter()
        .enumerate()
        .map(|(n, s)| {
            let mut p = TopPanel::of_plan(
                &s.plan,
                Colouring::Bandwidth,
                format!(
                    "({}) t = {:.1} s, obstacles known {:?}",
                    letters.get(n).copied().unwrap_or("…"),
                    s.t_start,
                    s.known
                ),
            );
            p.known = Some(s.known.clone());
            p
        })
        .collect();
    let view = TopView {
        title: "Fig. 4-3: receding horizon (light grey: not yet sensed)".into(),
        obstacles: c.obstacles.clone(),
        colouring: Colouring::Bandwidth,
        panels,
    };
    let mut files = save(&view, &ctx.path("fig-4-3"))?;
    let csv = ctx.path("fig-4-3.csv");
    crate::report::csvlog::write_plan(&csv, &planned.plan)?;
    files.push(csv);
    let certified = planned.certified();
    say(&format!(
        "Fig. 4-3: {} plans, stitched plan certified {certified}, arrival {:.2} s",
        planned.segments.len(),
        planned.plan.t.last().copied().unwrap_or(0.0)
    ));
    Ok(Outcome {
        summary: json!({
            "plans": planned.segments.len(),
            "segments": planned.details.get("segments"),
            "certified": certified,
            "t_final": planned.plan.t.last(),
            "min_obstacle_margin": planned.min_obstacle_margin(&sc),
        }),
        ok: certified,
        files,
    })
}

/// Table 4.2: closed-loop effort, optimised bandwidth versus static `α_max`.
fn table_4_2_item(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let c = ctx.collision("collision-dtmpc.toml")?;
    let t = table_4_2(&c, ctx.runs, ctx.seed)?;
    say(&format!("Table 4.2: closed-loop effort ∫‖u + g‖² dt, {} paired runs (seed {}), white-noise disturbance, f32 firmware", t.runs, t.seed));
    say(&format!(
        "  optimised alpha (plan mean {:.3}): mean {:.3}, std {:.3}, range [{:.3}, {:.3}]",
        t.plan_mean_alpha, t.optimised.mean, t.optimised.std, t.optimised.min, t.optimised.max
    ));
    say(&format!(
        "  static alpha = {}:            mean {:.3}, std {:.3}, range [{:.3}, {:.3}]",
        t.alpha_max,
        t.static_alpha_max.mean,
        t.static_alpha_max.std,
        t.static_alpha_max.min,
        t.static_alpha_max.max
    ));
    say(&format!("  reduction {:.1} % (thesis {:.1} %); optimised lower in {} of {} runs; runs with a tube violation: {}; {:.1} s", t.reduction_percent, t.thesis_reduction_percent, t.runs_optimised_lower, t.runs, t.runs_with_violations, t.wall_seconds));
    let csv = ctx.path("table-4.2.csv");
    crate::report::csvlog::write_rows(&csv, &t.per_run)?;
    let mut v = serde_json::to_value(&t).map_err(|e| Error::Invalid(e.to_string()))?;
    if let Some(o) = v.as_object_mut() {
        o.remove("per_run");
    }
    Ok(Outcome {
        summary: v,
        ok: t.runs_with_violations == 0,
        files: vec![csv],
    })
}

/// The wing-rock DTMPC plan (Problem 7) and its problem.
fn wing_rock_plan(ctx: &Context) -> Result<(WingRockProblem, Plan), Error> {
    let w = ctx
        .scenario("wing-rock-dtmpc.toml")?
        .into_wing_rock()
        .ok_or(Error::Invalid(
            "wing-rock-dtmpc.toml has no [wing_rock]".into(),
        ))?;
    let problem = WingRockProblem::new(&w)?;
    let plan = problem.solve(&ScpSettings::default());
    if !usable(&plan) {
        return Err(Error::no_certified_plan("wing-rock plan", &plan.status));
    }
    Ok((problem, plan))
}

/// Per plan, the roll reference coloured by its bandwidth; then one panel with every plan's
/// bandwidth `α(t)` and vertical marks at `marks`.
pub fn bandwidth_panels(plans: &[(&str, &Plan)], marks: &[(f64, &str)]) -> Vec<Panel> {
    let (lo, hi) = plans
        .iter()
        .flat_map(|(_, p)| p.outputs[0].alpha.iter().copied())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    let mut out: Vec<Panel> = plans
        .iter()
        .map(|(name, p)| {
            let mut panel = Panel::new(
                &format!("roll reference coloured by the bandwidth of {name}"),
                "t (s)",
                "φ* (deg)",
            );
            panel.value_range = Some(("α (1/s)".into(), lo, hi));
            panel.lines.push(Line {
                values: Some(p.outputs[0].alpha.clone()),
                width: 4,
                ..Line::new(
                    name,
                    PALETTE[0],
                    xy(&p.t, p.outputs[0].y.iter().map(|v| v.to_degrees())),
                )
            });
            panel
        })
        .collect();
    let mut a = Panel::new("bandwidth α(t)", "t (s)", "α (1/s)");
    for (n, (name, p)) in plans.iter().enumerate() {
        a.lines.push(Line::new(
            name,
            PALETTE[n % PALETTE.len()],
            xy(&p.t, p.outputs[0].alpha.iter().copied()),
        ));
    }
    for (t, label) in marks {
        a.lines
            .push(Line::new(label, PALETTE[5], vec![(*t, lo), (*t, hi)]));
    }
    out.push(a);
    out
}

/// Fig. 4-7: the wing-rock roll reference coloured by the optimised bandwidth.
fn fig_4_7(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let (_, plan) = wing_rock_plan(ctx)?;
    let chart = Chart {
        title: "Fig. 4-7: wing-rock DTMPC, bandwidth along the roll reference".into(),
        panels: bandwidth_panels(&[("the DTMPC plan", &plan)], &[]),
    };
    let mut files = save(&chart, &ctx.path("fig-4-7"))?;
    let csv = ctx.path("fig-4-7.csv");
    crate::report::csvlog::write_plan(&csv, &plan)?;
    files.push(csv);
    // Bandwidth at large roll angles versus near zero (the figure's claim).
    let o = &plan.outputs[0];
    let big = o.y.iter().fold(0.0f64, |m, v| m.max(v.abs())) * 0.5;
    let mean = |near: bool| {
        let v: Vec<f64> =
            o.y.iter()
                .zip(&o.alpha)
                .filter(|(y, _)| (y.abs() >= big) == near)
                .map(|(_, a)| *a)
                .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let (a_big, a_small) = (mean(true), mean(false));
    say(&format!(
        "Fig. 4-7: mean alpha {:.3}, max Omega {:.3} deg; mean alpha where |φ*| ≥ half its peak {a_big:.3}, elsewhere {a_small:.3}",
        plan.mean_alpha(),
        plan.max_omega().to_degrees()
    ));
    Ok(Outcome {
        summary: json!({"mean_alpha": plan.mean_alpha(), "max_omega_deg": plan.max_omega().to_degrees(),
            "mean_alpha_large_roll": a_big, "mean_alpha_small_roll": a_small,
            "scp_iterations": plan.scp_iterations, "certified": plan.certificate.certified}),
        ok: true,
        files,
    })
}

/// Fig. 4-8: `Φ` and `Ω` for `α_lo`, `α_hi` and the optimum, against `Ω_max`.
fn fig_4_8(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let (problem, plan) = wing_rock_plan(ctx)?;
    let w = problem.spec().clone();
    let n = problem.grid().len();
    let tubes = [
        ("α = α_lo", vec![w.alpha_lo; n]),
        ("α = α_hi", vec![w.alpha_hi; n]),
        ("optimised α(t)", plan.outputs[0].alpha.clone()),
    ]
    .map(|(name, a)| (name, problem.certified_tube(&a)));
    let t = problem.grid();
    let mut phi = Panel::new("(a) boundary layer Φ", "t (s)", "Φ (deg/s)");
    let mut omega = Panel::new("(b) tracking error bound Ω", "t (s)", "Ω (deg)");
    let mut rows: Vec<Vec<f64>> = t.iter().map(|v| vec![*v]).collect();
    let mut maxima = serde_json::Map::new();
    for (n, (name, tube)) in tubes.iter().enumerate() {
        let tube = tube
            .as_ref()
            .ok_or_else(|| Error::Invalid(format!("{name}: propagation failed")))?;
        let colour = [PALETTE[3], PALETTE[1], PALETTE[0]][n];
        phi.lines.push(Line::new(
            name,
            colour,
            xy(t, tube.phi.iter().map(|p| p.x.to_degrees())),
        ));
        omega.lines.push(Line::new(
            name,
            colour,
            xy(t, tube.omega.iter().map(|p| p.x.to_degrees())),
        ));
        for (r, (p, o)) in rows.iter_mut().zip(tube.phi.iter().zip(&tube.omega)) {
            r.extend([p.x, o.x]);
        }
        let worst = tube.omega_max.iter().fold(0.0f64, |m, o| m.max(o.x));
        maxima.insert(
            name.to_string(),
            json!({"max_omega_deg": worst.to_degrees(), "meets_omega_max": worst <= w.omega_max[0]}),
        );
        say(&format!(
            "Fig. 4-8: {name}: max Omega {:.3} deg (limit {:.3} deg){}",
            worst.to_degrees(),
            w.omega_max[0].to_degrees(),
            if worst <= w.omega_max[0] {
                ""
            } else {
                " — exceeds"
            }
        ));
    }
    omega.lines.push(Line::new(
        "Ω_max",
        PALETTE[5],
        vec![
            (0.0, w.omega_max[0].to_degrees()),
            (w.t_final, w.omega_max[0].to_degrees()),
        ],
    ));
    let chart = Chart {
        title: "Fig. 4-8: wing-rock tube for the bandwidth limits and the optimum (certified)"
            .into(),
        panels: vec![phi, omega],
    };
    let mut files = save(&chart, &ctx.path("fig-4-8"))?;
    let csv = ctx.path("fig-4-8.csv");
    write_table(
        &csv,
        &[
            "t",
            "phi_lo",
            "omega_lo",
            "phi_hi",
            "omega_hi",
            "phi_opt",
            "omega_opt",
        ],
        &rows,
    )?;
    files.push(csv);
    let opt_ok = maxima
        .get("optimised α(t)")
        .and_then(|v| v["meets_omega_max"].as_bool())
        .unwrap_or(false);
    Ok(Outcome {
        summary: json!({"omega_max_deg": w.omega_max[0].to_degrees(), "tubes": maxima}),
        ok: opt_ok,
        files,
    })
}

/// Figs. 6-1 and 6-9: the disturbance a host-in-the-loop run applied.
fn disturbance_figure(
    ctx: &mut Context,
    id: &str,
    run: &HilSummary,
    axes: &[&str],
    unit: &str,
    title: &str,
    say: &mut dyn FnMut(&str),
) -> Result<Outcome, Error> {
    let tr = thin(&run.trace, 10);
    let t: Vec<f64> = tr.iter().map(|r| r.t).collect();
    let mut p = Panel::new("disturbance d(t) per output", "t (s)", unit);
    for (j, axis) in axes.iter().enumerate() {
        p.lines.push(Line::new(
            axis,
            PALETTE[j],
            xy(&t, tr.iter().map(|r| r.d.get(j).copied().unwrap_or(0.0))),
        ));
    }
    let mut files = save(
        &Chart {
            title: title.into(),
            panels: vec![p],
        },
        &ctx.path(id),
    )?;
    let csv = ctx.path(&format!("{id}.csv"));
    let mut header = vec!["t"];
    header.extend(axes);
    write_table(
        &csv,
        &header,
        &tr.iter()
            .map(|r| std::iter::once(r.t).chain(r.d.iter().copied()).collect())
            .collect::<Vec<_>>(),
    )?;
    files.push(csv);
    let peak = run
        .trace
        .iter()
        .flat_map(|r| r.d.iter().map(|v| v.abs()))
        .fold(0.0, f64::max);
    say(&format!(
        "{title}: peak |d| {peak:.4} over {:.1} s",
        run.sim_seconds
    ));
    Ok(Outcome {
        summary: json!({"peak_abs_d": peak, "sim_seconds": run.sim_seconds, "seed": HIL_SEED}),
        ok: true,
        files,
    })
}

/// Figs. 6-2 and 6-8: the plans of an ADTMPC collision run, first to last, with the flown
/// path.
fn adaptive_collision_figure(
    ctx: &mut Context,
    id: &str,
    run: &MissionRun,
    noise: &str,
    say: &mut dyn FnMut(&str),
) -> Result<Outcome, Error> {
    let obstacles = ctx.collision("adtmpc-min-time.toml")?.obstacles;
    let n = run.plans.len();
    let s = &run.summary;
    let view = mission_top_view(
        run,
        &obstacles,
        &format!(
            "Fig. {}: ADTMPC host in the loop, {noise} (green: flown)",
            &id[4..]
        ),
    );
    let mut files = save(&view, &ctx.path(id))?;
    let csv = ctx.path(&format!("{id}.csv"));
    let rows: Vec<Vec<f64>> = s
        .plans
        .iter()
        .map(|p| {
            vec![
                f64::from(p.plan),
                p.t_start,
                p.t_end,
                p.replaced_end,
                p.theta_lo.first().map_or(f64::NAN, |v| f64::from(*v)),
                p.theta_hi.first().map_or(f64::NAN, |v| f64::from(*v)),
                p.solve_ms,
                f64::from(u8::from(p.outcome == "flown")),
            ]
        })
        .collect();
    write_table(
        &csv,
        &[
            "plan",
            "t_start",
            "t_end",
            "replaced_end",
            "cd_lo",
            "cd_hi",
            "solve_ms",
            "flown",
        ],
        &rows,
    )?;
    files.push(csv);
    let arrivals = run.arrivals();
    say(&format!(
        "Fig. {}: {} plans, arrival {}; tube exits {}, collisions {}, truth always inside {}; C_d box → [{:.5}, {:.5}]",
        &id[4..],
        n,
        arrivals.iter().map(|a| format!("{a:.2}")).collect::<Vec<_>>().join(" → "),
        s.violations,
        s.collisions,
        s.truth_always_inside,
        s.final_theta_lo.first().copied().unwrap_or(f64::NAN),
        s.final_theta_hi.first().copied().unwrap_or(f64::NAN),
    ));
    Ok(Outcome {
        summary: json!({"noise": noise, "seed": HIL_SEED, "plans": n, "arrival_s": arrivals,
            "violations": s.violations, "collisions": s.collisions,
            "truth_always_inside": s.truth_always_inside,
            "final_cd": [s.final_theta_lo.first(), s.final_theta_hi.first()],
            "reduction_percent": s.reduction_percent.first()}),
        ok: s.violations == 0 && s.collisions == 0 && s.truth_always_inside,
        files,
    })
}

/// The top view of a collision mission: its first, a middle and its last plan (the
/// thesis's panels (a)–(c) of Figs. 6-2 and 6-8), each with its box and arrival, and the
/// path flown while it was the node's plan.
pub fn mission_top_view(
    run: &MissionRun,
    obstacles: &[host_planner::scenario::Obstacle],
    title: &str,
) -> TopView {
    let n = run.plans.len();
    let mut picks: Vec<usize> = vec![0, n / 2, n.saturating_sub(1)];
    picks.dedup();
    let letters = ["a", "b", "c"];
    let panels: Vec<TopPanel> = picks
        .iter()
        .enumerate()
        .filter_map(|(m, &k)| {
            let fp = run.plans.get(k)?;
            let arrival = fp.arrival();
            let model = &fp.plan.model;
            let (lo, hi) = match (model.theta_hat.first(), model.theta_tilde.first()) {
                (Some(h), Some(w)) => (h - w, h + w),
                _ => (f64::NAN, f64::NAN),
            };
            let mut p = TopPanel::of_plan(
                &fp.plan,
                Colouring::Speed,
                format!(
                    "({}) plan {} of {n} from t = {:.1} s: C_d ∈ [{lo:.3}, {hi:.3}], arrives {arrival:.2} s",
                    letters[m],
                    k + 1,
                    fp.from
                ),
            );
            let until = run.plans.get(k + 1).map_or(f64::INFINITY, |next| next.from);
            p.flown = run
                .summary
                .trace
                .iter()
                .filter(|r| r.t <= until)
                .step_by(10)
                .filter_map(|r| Some((*r.y.first()?, *r.y.get(1)?)))
                .collect();
            Some(p)
        })
        .collect();
    TopView {
        title: title.into(),
        obstacles: obstacles.to_vec(),
        colouring: Colouring::Speed,
        panels,
    }
}

/// `N = 0`, `N = D/2`, `N = D`, `N = 2D`, … for a noise bound `N = x D`.
fn noise_label(x: f64) -> String {
    match x {
        0.0 => "N = 0".into(),
        0.5 => "N = D/2".into(),
        1.0 => "N = D".into(),
        x => format!("N = {x}D"),
    }
}

/// Figs. 6-3 to 6-7: the acceleration (true and measured) and the `C_d` bounds while the
/// initial plan is tracked at one noise level.
fn identification_figure(
    ctx: &mut Context,
    id: &str,
    say: &mut dyn FnMut(&str),
) -> Result<Outcome, Error> {
    let level = ["fig-6-3", "fig-6-4", "fig-6-5", "fig-6-6", "fig-6-7"]
        .iter()
        .position(|x| *x == id)
        .ok_or(Error::Invalid("not an identification figure".into()))?;
    let runs = ctx.identification()?;
    let r = runs
        .get(level)
        .ok_or(Error::Invalid("missing noise level".into()))?
        .clone();
    let nd = noise_label(r.row.noise_over_d);

    let mut panels = Vec::new();
    // The y axis carries the motion (the plan flies along y).
    if r.row.noise_over_d > 0.0 {
        let step = 2;
        let t = thin(&r.t, step);
        let mut a = Panel::new("(a) acceleration along y", "t (s)", "ÿ (m/s²)");
        a.lines.push(Line {
            label: Some("measured".into()),
            ..Line::thin(
                PALETTE[1],
                xy(&t, thin(&r.accel_measured, step).iter().map(|v| v[1])),
            )
        });
        a.lines.push(Line::new(
            "true",
            PALETTE[0],
            xy(&t, thin(&r.accel_true, step).iter().map(|v| v[1])),
        ));
        panels.push(a);
    }
    let mut b = Panel::new(
        &format!(
            "{}C_d bounds: width reduced {:.1} % (thesis {:.1} %)",
            if panels.is_empty() { "" } else { "(b) " },
            r.row.reduction_percent,
            r.row.thesis_percent
        ),
        "t (s)",
        "C_d",
    );
    b.lines.push(Line::new(
        "upper",
        PALETTE[0],
        xy(&r.t, r.cd_hi.iter().copied()),
    ));
    b.lines.push(Line::new(
        "lower",
        PALETTE[1],
        xy(&r.t, r.cd_lo.iter().copied()),
    ));
    let t_end = r.t.last().copied().unwrap_or(0.0);
    b.lines.push(Line::new(
        "true 0.15",
        PALETTE[5],
        vec![(0.0, 0.15), (t_end, 0.15)],
    ));
    panels.push(b);
    let chart = Chart {
        title: format!(
            "Fig. {}: C_d identification, initial ADTMPC plan tracked, {nd}",
            &id[4..]
        ),
        panels,
    };
    let mut files = save(&chart, &ctx.path(id))?;
    let csv = ctx.path(&format!("{id}.csv"));
    let rows: Vec<Vec<f64>> = (0..r.t.len())
        .map(|k| {
            vec![
                r.t[k],
                r.accel_true[k][1],
                r.accel_measured[k][1],
                r.cd_lo[k],
                r.cd_hi[k],
            ]
        })
        .collect();
    write_table(
        &csv,
        &["t", "accel_true_y", "accel_measured_y", "cd_lo", "cd_hi"],
        &rows,
    )?;
    files.push(csv);
    say(&format!(
        "Fig. {}: {nd}: C_d ∈ [{:.5}, {:.5}], reduction {:.1} % (thesis {:.1} %), sound {}",
        &id[4..],
        r.row.cd_lo,
        r.row.cd_hi,
        r.row.reduction_percent,
        r.row.thesis_percent,
        r.row.sound
    ));
    Ok(Outcome {
        summary: serde_json::to_value(r.row).map_err(|e| Error::Invalid(e.to_string()))?,
        ok: r.row.sound,
        files,
    })
}

/// Table 6.2: the `C_d` box per noise level (the initial plan tracked).
fn table_6_2_item(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let rows: Vec<NoiseRow> = ctx.identification()?.iter().map(|r| r.row).collect();
    say("Table 6.2: C_d identification, initial ADTMPC plan tracked, true C_d = 0.15");
    say(NoiseRow::HEADER);
    for r in &rows {
        say(&r.line());
    }
    let csv = ctx.path("table-6.2.csv");
    crate::report::csvlog::write_rows(&csv, &rows)?;
    Ok(Outcome {
        summary: serde_json::to_value(&rows).map_err(|e| Error::Invalid(e.to_string()))?,
        ok: rows.iter().all(|r| r.sound),
        files: vec![csv],
    })
}

/// The wing-rock box reported over time, starting from the prior.
fn bounds_over_time(run: &MissionRun) -> Vec<(f64, Vec<f64>, Vec<f64>)> {
    let first = run.plans.first().map(|p| {
        let m = &p.plan.model;
        (
            0.0,
            m.theta_hat
                .iter()
                .zip(&m.theta_tilde)
                .map(|(h, w)| h - w)
                .collect(),
            m.theta_hat
                .iter()
                .zip(&m.theta_tilde)
                .map(|(h, w)| h + w)
                .collect(),
        )
    });
    first
        .into_iter()
        .chain(
            run.summary
                .bounds_history
                .iter()
                .map(|b| (b.t, b.lo.clone(), b.hi.clone())),
        )
        .collect()
}

/// One panel per parameter: the box the node reported over time (a step line per corner)
/// and the truth, captioned with the width reduction (and the thesis's, when given).
pub fn bounds_panels(run: &MissionRun, names: &[&str], thesis: Option<&[f64]>) -> Vec<Panel> {
    let s = &run.summary;
    let hist = bounds_over_time(run);
    let t_end = s.sim_seconds;
    let letters = ["a", "b", "c", "d", "e", "f"];
    names
        .iter()
        .enumerate()
        .map(|(j, name)| {
            let thesis = thesis
                .and_then(|t| t.get(j))
                .map_or(String::new(), |t| format!(" (thesis {t:.1} %)"));
            let mut p = Panel::new(
                &format!(
                    "({}) {name}: width reduced {:.1} %{thesis}",
                    letters.get(j).copied().unwrap_or("…"),
                    s.reduction_percent.get(j).copied().unwrap_or(f64::NAN),
                ),
                "t (s)",
                name,
            );
            let corner = |upper: bool| -> Vec<(f64, f64)> {
                let mut v: Vec<(f64, f64)> = Vec::new();
                for h in &hist {
                    let Some(y) = (if upper { h.2.get(j) } else { h.1.get(j) }).copied() else {
                        continue;
                    };
                    if let Some(prev) = v.last().map(|p| p.1) {
                        v.push((h.0, prev));
                    }
                    v.push((h.0, y));
                }
                if let Some(last) = v.last().copied() {
                    v.push((t_end, last.1));
                }
                v
            };
            p.lines.push(Line::new("upper", PALETTE[0], corner(true)));
            p.lines.push(Line::new("lower", PALETTE[1], corner(false)));
            if let Some(truth) = s.true_theta.get(j) {
                p.lines.push(Line::new(
                    "true",
                    PALETTE[5],
                    vec![(0.0, *truth), (t_end, *truth)],
                ));
            }
            p
        })
        .collect()
}

/// Fig. 6-10: the wing-rock coefficients' bounds over time against the truth.
fn fig_6_10(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let run = ctx.wing_rock()?.clone();
    let s = &run.summary;
    let hist = bounds_over_time(&run);
    let names = ["a1", "a2", "a3", "a4"];
    let panels = bounds_panels(&run, &names, Some(&TABLE_6_4_THESIS));
    let chart = Chart {
        title:
            "Fig. 6-10: wing-rock coefficient bounds reported by the node (host in the loop, N = 0)"
                .into(),
        panels,
    };
    let mut files = save(&chart, &ctx.path("fig-6-10"))?;
    let csv = ctx.path("fig-6-10.csv");
    let rows: Vec<Vec<f64>> = hist
        .iter()
        .map(|(t, lo, hi)| {
            std::iter::once(*t)
                .chain(lo.iter().copied())
                .chain(hi.iter().copied())
                .collect()
        })
        .collect();
    write_table(
        &csv,
        &[
            "t", "a1_lo", "a2_lo", "a3_lo", "a4_lo", "a1_hi", "a2_hi", "a3_hi", "a4_hi",
        ],
        &rows,
    )?;
    files.push(csv);
    say(&format!(
        "Fig. 6-10: {} reports; truth always inside {}; reductions {}",
        s.bounds_history.len(),
        s.truth_always_inside,
        s.reduction_percent
            .iter()
            .map(|r| format!("{r:.1} %"))
            .collect::<Vec<_>>()
            .join(" / ")
    ));
    Ok(Outcome {
        summary: json!({"reports": s.bounds_history.len(), "truth_always_inside": s.truth_always_inside,
            "reduction_percent": s.reduction_percent, "thesis_percent": TABLE_6_4_THESIS}),
        ok: s.truth_always_inside && s.violations == 0,
        files,
    })
}

/// Mean of `v` over the knots with `t ≥ from`.
fn mean_from(t: &[f64], v: &[f64], from: f64) -> f64 {
    let x: Vec<f64> = t
        .iter()
        .zip(v)
        .filter(|(t, _)| **t >= from)
        .map(|(_, v)| *v)
        .collect();
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// Fig. 6-11: the DTMPC bandwidth and the ADTMPC re-optimised one, and the factor between
/// them after the switch.
fn fig_6_11(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let run = ctx.wing_rock()?.clone();
    let (first, last) = match (run.plans.first(), run.plans.last()) {
        (Some(f), Some(l)) if run.plans.len() > 1 => (f, l),
        _ => {
            return Err(Error::Invalid(
                "the wing-rock run was never re-planned".into(),
            ))
        }
    };
    let switch = last.from;
    let marks = [(switch, "last switch")];
    let panels = bandwidth_panels(
        &[
            ("(a) DTMPC (prior box)", &first.plan),
            ("(b) ADTMPC (identified box)", &last.plan),
        ],
        &marks,
    );
    let chart = Chart {
        title: "Fig. 6-11: wing-rock bandwidth before and after SMID (host in the loop, N = 0)"
            .into(),
        panels,
    };
    let mut files = save(&chart, &ctx.path("fig-6-11"))?;
    let csv = ctx.path("fig-6-11.csv");
    let rows: Vec<Vec<f64>> = (0..first.plan.t.len().min(last.plan.t.len()))
        .map(|k| {
            vec![
                first.plan.t[k],
                first.plan.outputs[0].y[k],
                first.plan.outputs[0].alpha[k],
                last.plan.outputs[0].alpha[k],
            ]
        })
        .collect();
    write_table(
        &csv,
        &["t", "phi_ref", "alpha_dtmpc", "alpha_adtmpc"],
        &rows,
    )?;
    files.push(csv);
    let before = mean_from(&first.plan.t, &first.plan.outputs[0].alpha, switch);
    let after = mean_from(&last.plan.t, &last.plan.outputs[0].alpha, switch);
    let first_switch = run.plans.get(1).map_or(switch, |p| p.from);
    let before1 = mean_from(&first.plan.t, &first.plan.outputs[0].alpha, first_switch);
    let after1 = mean_from(&last.plan.t, &last.plan.outputs[0].alpha, first_switch);
    let factor = before / after;
    // The thesis's comparison: the bandwidth after t = 6 s, where it re-optimised once.
    let before6 = mean_from(&first.plan.t, &first.plan.outputs[0].alpha, 6.0);
    let after6 = mean_from(&last.plan.t, &last.plan.outputs[0].alpha, 6.0);
    let factor6 = before6 / after6;
    say(&format!(
        "Fig. 6-11: {} plans; mean alpha over t ≥ 6 s {before6:.3} → {after6:.3}: factor {factor6:.2} (thesis {FIG_6_11_THESIS_FACTOR}); after the last switch (t = {switch:.2} s) {factor:.2}; after the first (t = {first_switch:.2} s) {:.2}",
        run.plans.len(),
        before1 / after1
    ));
    Ok(Outcome {
        summary: json!({"plans": run.plans.len(), "factor_after_6s": factor6,
            "mean_alpha_after_6s_before": before6, "mean_alpha_after_6s_after": after6,
            "min_alpha_last_plan": last.plan.outputs[0].alpha.iter().copied().fold(f64::INFINITY, f64::min),
            "last_switch_s": switch, "mean_alpha_before": before,
            "mean_alpha_after": after, "factor": factor, "first_switch_s": first_switch,
            "factor_after_first_switch": before1 / after1, "thesis_factor": FIG_6_11_THESIS_FACTOR,
            "certified": usable(&last.plan)}),
        ok: usable(&last.plan),
        files,
    })
}

/// Table 6.4: wing-rock width reductions.
fn table_6_4_item(ctx: &mut Context, say: &mut dyn FnMut(&str)) -> Result<Outcome, Error> {
    let s = ctx.wing_rock()?.summary.clone();
    #[derive(serde::Serialize)]
    struct Row {
        parameter: &'static str,
        lo: f64,
        hi: f64,
        reduction_percent: f64,
        thesis_percent: f64,
    }
    let rows: Vec<Row> = ["a1", "a2", "a3", "a4"]
        .into_iter()
        .zip(TABLE_6_4_THESIS)
        .enumerate()
        .map(|(j, (parameter, thesis_percent))| Row {
            parameter,
            lo: s.final_theta_lo.get(j).copied().unwrap_or(f64::NAN),
            hi: s.final_theta_hi.get(j).copied().unwrap_or(f64::NAN),
            reduction_percent: s.reduction_percent.get(j).copied().unwrap_or(f64::NAN),
            thesis_percent,
        })
        .collect();
    say(&format!("Table 6.4: wing-rock ADTMPC, width reduction of a1..a4 after {:.0} s (host in the loop, N = 0, seed {HIL_SEED})", s.sim_seconds));
    for r in &rows {
        say(&format!(
            "  {}: [{:+.4}, {:+.4}] reduced {:5.1} % (thesis {:5.1} %)",
            r.parameter, r.lo, r.hi, r.reduction_percent, r.thesis_percent
        ));
    }
    let csv = ctx.path("table-6.4.csv");
    crate::report::csvlog::write_rows(&csv, &rows)?;
    Ok(Outcome {
        summary: json!({"rows": rows, "violations": s.violations, "replans": s.replans,
            "truth_always_inside": s.truth_always_inside}),
        ok: s.violations == 0 && s.truth_always_inside,
        files: vec![csv],
    })
}
