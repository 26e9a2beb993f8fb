//! `harness run SCENARIO`: plan, fly host-in-the-loop, plot, summarise — the whole loop on
//! one scenario file.
//!
//! - ADTMPC scenarios (a collision scenario with `[collision.minimum_time]`, or a wing-rock
//!   scenario) fly their mission ([`crate::hil::missions::scenario_hil`]): the first plan with the
//!   prior box, re-planned with every box the node's SMID reports.
//! - Every other collision scenario (DTMPC with optimised or fixed bandwidth, receding
//!   horizon — its stitched plan) is planned once and that certified plan is flown as it is
//!   ([`crate::hil::missions::fixed_plan_hil`]); the node still identifies and reports.
//! - A scenario without a certified plan (the constant-bound variant) is reported with the
//!   planner's status and the binding constraint; nothing is flown.
//!
//! The flight conditions come from the file's `[flight]` table (noise, seed, link faults).
//! Written to the output folder: `plan.csv`, `trace.csv` (every control period: `t`, `y`,
//! `ẏ`, `u`, `d`), `bounds.csv` (every box the node reported), `summary.json` (the plan's
//! summary as `harness plan` writes it, the flight's [`crate::hil::HilSummary`], the
//! conditions and the files), and the figures `top-view` (collision) or `bandwidth` (wing
//! rock) and `flight`, each as SVG and PNG.

use crate::experiments::reproduce::{bandwidth_panels, bounds_panels, mission_top_view};
use crate::hil::missions::{fixed_plan_hil, scenario_hil, HilOptions, MissionRun, NodeSite};
use crate::hil::HilSummary;
use crate::report::plots::{save, Chart, Line, Panel, PALETTE};
use crate::Error;
use host_planner::planning::{plan_scenario, Planned};
use host_planner::scenario::{Flight, Scenario};
use host_planner::scp::ScpSettings;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// What a run produced.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// `summary.json`'s content.
    pub summary: Value,
    /// A certified plan was flown and every guarantee held (no tube exit, no collision, the
    /// truth inside every reported box, no corrupted frame accepted).
    pub ok: bool,
    /// Files written.
    pub files: Vec<PathBuf>,
}

/// Output names of a scenario's problem.
fn output_names(sc: &Scenario) -> Vec<&'static str> {
    match sc.collision() {
        None => vec!["roll"],
        Some(c) => ["x", "y", "z"].into_iter().take(c.outputs()).collect(),
    }
}

fn parameter_names(sc: &Scenario) -> Vec<&'static str> {
    if sc.wing_rock().is_some() {
        vec!["a1", "a2", "a3", "a4"]
    } else {
        vec!["C_d"]
    }
}

/// The flight chart: outputs, commands, and the identified box.
fn flight_chart(sc: &Scenario, run: &MissionRun) -> Chart {
    let s = &run.summary;
    let tr: Vec<_> = s.trace.iter().step_by(5).collect();
    let t: Vec<f64> = tr.iter().map(|r| r.t).collect();
    let names = output_names(sc);
    let mut y = Panel::new("outputs flown", "t (s)", "y");
    let mut u = Panel::new("commands from the node", "t (s)", "u");
    for (j, name) in names.iter().enumerate() {
        let c = PALETTE[j % PALETTE.len()];
        y.lines.push(Line::new(
            name,
            c,
            t.iter()
                .copied()
                .zip(tr.iter().map(|r| r.y.get(j).copied().unwrap_or(f64::NAN)))
                .collect(),
        ));
        u.lines.push(Line::new(
            name,
            c,
            t.iter()
                .copied()
                .zip(tr.iter().map(|r| r.u.get(j).copied().unwrap_or(f64::NAN)))
                .collect(),
        ));
    }
    let mut panels = vec![y, u];
    panels.extend(bounds_panels(run, &parameter_names(sc), None));
    Chart {
        title: format!(
            "{}: host in the loop — {} plan(s), {} tube exits, {} collisions",
            sc.name,
            run.plans.len(),
            s.violations,
            s.collisions
        ),
        panels,
    }
}

/// Plans, flies, plots and summarises `sc` into `out`; `say` gets progress lines.
pub fn run_scenario(
    sc: &Scenario,
    flight: &Flight,
    out: &Path,
    say: &mut dyn FnMut(&str),
) -> Result<RunReport, Error> {
    std::fs::create_dir_all(out).map_err(|e| Error::file(out, e))?;
    let mut files = Vec::new();
    let opts = HilOptions {
        noise_over_d: flight.noise_over_d,
        seed: flight.seed,
        faults: crate::link::FaultConfig {
            drop: flight.drop,
            corrupt: flight.corrupt,
            duplicate: flight.duplicate,
            delay: flight.delay,
            max_delay_ticks: 20,
            seed: flight.seed.wrapping_mul(7919),
        },
        record_trace: true,
        clock: crate::hil::Clock::LockStep,
    };
    let adaptive =
        sc.wing_rock().is_some() || sc.collision().is_some_and(|c| c.minimum_time.is_some());
    let (planned, run) = if adaptive {
        say(&format!(
            "{}: ADTMPC mission, host in the loop (N = {} D, seed {})",
            sc.name, flight.noise_over_d, flight.seed
        ));
        match scenario_hil(sc, &opts, NodeSite::InProcess, |l| say(&format!("  {l}"))) {
            Ok(run) => {
                let first = run
                    .plans
                    .first()
                    .ok_or(Error::Invalid("the node never took a plan".into()))?
                    .plan
                    .clone();
                (Planned::of(first), Some(run))
            }
            // No certified first plan: plan alone for the status and the binding constraint.
            Err(Error::NoCertifiedPlan { .. }) => {
                (plan_scenario(sc, &ScpSettings::default(), |_| {})?, None)
            }
            Err(e) => return Err(e),
        }
    } else {
        say(&format!("{}: planning", sc.name));
        // Planned with the box the node holds (f32, rounded outward).
        let mut flown = sc.clone();
        if let Some(c) = sc.collision() {
            flown.problem =
                host_planner::scenario::Problem::Collision(crate::hil::missions::with_f32_box(c));
        }
        let planned = plan_scenario(&flown, &ScpSettings::default(), |l| say(&format!("  {l}")))?;
        let c = flown.collision().ok_or(Error::Invalid(
            "a flight of a fixed plan needs a collision problem".into(),
        ))?;
        if planned.certified() {
            say(&format!(
                "  certified plan, {:.2} s, {} SCP iterations; flying it host in the loop (N = {} D, seed {})",
                planned.plan.t.last().copied().unwrap_or(0.0),
                planned.plan.scp_iterations,
                flight.noise_over_d,
                flight.seed
            ));
            let truth = sc.truth_table()?;
            let log = |l: &str| say(&format!("  {l}"));
            let plan = planned.plan.clone();
            let site = NodeSite::InProcess;
            let run = match c.outputs() {
                1 => fixed_plan_hil::<1>(c, truth, plan, &opts, site, log)?,
                2 => fixed_plan_hil::<2>(c, truth, plan, &opts, site, log)?,
                _ => fixed_plan_hil::<3>(c, truth, plan, &opts, site, log)?,
            };
            (planned, Some(run))
        } else {
            (planned, None)
        }
    };
    let plan_csv = out.join("plan.csv");
    crate::report::csvlog::write_plan(&plan_csv, &planned.plan)?;
    files.push(plan_csv);
    let plan_summary = planned.summary(sc);
    let Some(run) = run else {
        let binding = planned
            .plan
            .certificate
            .binding()
            .map_or(String::new(), |(n, m)| format!(", binding {n} by {m:.4}"));
        say(&format!(
            "  no certified plan: {}{binding}; nothing flown",
            planned.plan.status
        ));
        let summary = json!({"scenario": sc.name, "plan": plan_summary, "flown": false,
            "flight_conditions": flight});
        let p = out.join("summary.json");
        std::fs::write(&p, summary.to_string()).map_err(|e| Error::file(&p, e))?;
        files.push(p);
        return Ok(RunReport {
            summary,
            ok: false,
            files,
        });
    };
    let s: &HilSummary = &run.summary;
    // The trace and the boxes.
    let names = output_names(sc);
    let mut header = vec!["t".to_string()];
    for q in ["y", "ydot", "u", "d"] {
        header.extend(names.iter().map(|n| format!("{q}_{n}")));
    }
    let rows: Vec<Vec<f64>> = s
        .trace
        .iter()
        .map(|r| {
            std::iter::once(r.t)
                .chain(r.y.iter().chain(&r.ydot).chain(&r.u).chain(&r.d).copied())
                .collect()
        })
        .collect();
    let trace_csv = out.join("trace.csv");
    crate::report::csvlog::write_table(&trace_csv, &header, &rows)?;
    files.push(trace_csv);
    let params = parameter_names(sc);
    let mut header = vec!["t".to_string()];
    header.extend(params.iter().map(|p| format!("{p}_lo")));
    header.extend(params.iter().map(|p| format!("{p}_hi")));
    let rows: Vec<Vec<f64>> = s
        .bounds_history
        .iter()
        .map(|b| {
            std::iter::once(b.t)
                .chain(b.lo.iter().chain(&b.hi).copied())
                .collect()
        })
        .collect();
    let bounds_csv = out.join("bounds.csv");
    crate::report::csvlog::write_table(&bounds_csv, &header, &rows)?;
    files.push(bounds_csv);
    // Figures.
    if let Some(c) = sc.collision() {
        files.extend(save(
            &mission_top_view(
                &run,
                &c.obstacles,
                &format!("{}: plans flown host in the loop (green: flown)", sc.name),
            ),
            &out.join("top-view"),
        )?);
    } else {
        let first = run.plans.first().map(|p| &p.plan);
        let last = run.plans.last().filter(|_| run.plans.len() > 1);
        let mut plans = Vec::new();
        if let Some(p) = first {
            plans.push(("the first plan (prior box)", p));
        }
        if let Some(l) = last {
            plans.push(("the last plan (identified box)", &l.plan));
        }
        let marks: Vec<(f64, &str)> = last.map(|l| (l.from, "last switch")).into_iter().collect();
        files.extend(save(
            &Chart {
                title: format!("{}: bandwidth along the roll reference", sc.name),
                panels: bandwidth_panels(&plans, &marks),
            },
            &out.join("bandwidth"),
        )?);
    }
    files.extend(save(&flight_chart(sc, &run), &out.join("flight"))?);
    let ok = planned.certified()
        && s.violations == 0
        && s.collisions == 0
        && s.truth_always_inside
        && s.accepted_corrupt_frames == 0;
    let arrivals = run.arrivals();
    say(&format!(
        "  flown {:.1} s in {:.2} s wall ({:.0}x real time; planning {:.1} s): {} plan(s), ends {}",
        s.sim_seconds,
        s.wall_seconds,
        s.realtime_factor,
        s.planning_seconds,
        run.plans.len(),
        arrivals
            .iter()
            .map(|a| format!("{a:.2} s"))
            .collect::<Vec<_>>()
            .join(" → ")
    ));
    say(&format!(
        "  tube exits {}, collisions {}, truth inside every box {}, corrupted frames accepted {}",
        s.violations, s.collisions, s.truth_always_inside, s.accepted_corrupt_frames
    ));
    for (j, p) in params.iter().enumerate() {
        say(&format!(
            "  {p}: [{:.5}, {:.5}] (true {}), width reduced {:.1} %",
            s.final_theta_lo.get(j).copied().unwrap_or(f64::NAN),
            s.final_theta_hi.get(j).copied().unwrap_or(f64::NAN),
            s.true_theta.get(j).copied().unwrap_or(f64::NAN),
            s.reduction_percent.get(j).copied().unwrap_or(f64::NAN)
        ));
    }
    let summary_path = out.join("summary.json");
    files.push(summary_path.clone());
    let summary = json!({
        "scenario": sc.name,
        "mission": if adaptive { "adtmpc" } else { "fixed-plan" },
        "plan": plan_summary,
        "flown": true,
        "ok": ok,
        "arrival_s": arrivals,
        "flight_conditions": flight,
        "flight": s,
        "files": files.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
    });
    std::fs::write(&summary_path, summary.to_string())
        .map_err(|e| Error::file(&summary_path, e))?;
    Ok(RunReport { summary, ok, files })
}
