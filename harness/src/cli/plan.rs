//! `harness plan SCENARIO`: plans a scenario file (DTMPC/ADTMPC by SCP on Clarabel),
//! certifies its tube, writes `plan.csv` and `summary.json`.

use super::{load_scenario, write_file, Outcome, Report};
use crate::sim::scenarios::DEG;
use host_planner::planning::{plan_scenario, Planned};
use host_planner::scp::ScpSettings;
use std::path::PathBuf;

/// Arguments of `harness plan`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The scenario (TOML).
    pub scenario: PathBuf,
    /// Output folder for plan.csv and summary.json.
    #[arg(long, default_value = "out/plan")]
    pub out: PathBuf,
    /// Print summary.json's content as the last stdout line.
    #[arg(long)]
    pub json: bool,
}

/// A planned scenario and where it was written.
pub struct PlanReport {
    name: String,
    planned: Planned,
    csv: PathBuf,
    json: String,
}

/// Plans, certifies and writes the files; the planner's progress lines go to stdout.
pub fn run(args: &Args) -> Outcome<PlanReport> {
    let sc = load_scenario(&args.scenario)?;
    let planned = plan_scenario(&sc, &ScpSettings::default(), |l| println!("  {l}"))
        .map_err(|e| format!("{}: {e}", args.scenario.display()))?;
    let csv = args.out.join("plan.csv");
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    crate::report::csvlog::write_plan(&csv, &planned.plan)
        .map_err(|e| format!("cannot write plan.csv: {e}"))?;
    let json = planned.summary(&sc).to_string();
    write_file(&args.out.join("summary.json"), &json)?;
    Ok(PlanReport {
        name: sc.name,
        planned,
        csv,
        json,
    })
}

impl Report for PlanReport {
    /// The plan is usable and its tube certified.
    fn passed(&self) -> bool {
        self.planned.certified()
    }
    fn print(&self) {
        let plan = &self.planned.plan;
        if let Some(px) = &self.planned.proximity {
            println!(
                "  within 1 m of obstacles ({} knots) / open ({}): mean planar alpha {:.3} / {:.3}, mean speed {:.3} / {:.3} m/s",
                px.knots_near, px.knots_open, px.mean_alpha_near, px.mean_alpha_open,
                px.mean_speed_near, px.mean_speed_open
            );
        }
        println!(
            "plan {}: {:?}, certified {}",
            self.name, plan.status, plan.certificate.certified
        );
        println!(
            "  SCP iterations {}, solve {:.1} ms, cost {:.4}",
            plan.scp_iterations, plan.solve_ms, plan.cost
        );
        println!(
            "  mean alpha {:.3}, max certified Omega {:.4} ({:.2} deg)",
            plan.mean_alpha(),
            plan.max_omega(),
            plan.max_omega() / DEG
        );
        for (name, m) in &plan.certificate.margins {
            println!("  margin {name}: {m:.6}");
        }
        println!("  wrote {} and summary.json", self.csv.display());
    }
    fn json(&self) -> String {
        self.json.clone()
    }
}
