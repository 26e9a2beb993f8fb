//! `harness run SCENARIO`: plans, flies host in the loop, plots and summarises one scenario
//! file (ADTMPC scenarios re-plan with the node's identified boxes; others fly their
//! certified plan), [`crate::experiments::mission_run`].

use super::{load_scenario, Outcome, Report, Unusable};
use crate::experiments::mission_run::{run_scenario, RunReport};
use std::path::PathBuf;

/// Arguments of `harness run`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The scenario (TOML); its `[flight]` table sets noise, seed and link faults.
    pub scenario: PathBuf,
    /// Output folder (plan.csv, trace.csv, bounds.csv, summary.json, figures).
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
    /// Override `[flight].noise_over_d` (accelerometer noise bound as a multiple of D).
    #[arg(long)]
    pub noise: Option<f64>,
    /// Override `[flight].seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print summary.json's content as the last stdout line.
    #[arg(long)]
    pub json: bool,
}

/// The mission's report and where its files went.
pub struct MissionReport {
    report: RunReport,
    out: PathBuf,
}

/// Runs the scenario's mission; its progress lines go to stdout.
pub fn run(args: &Args) -> Outcome<MissionReport> {
    let sc = load_scenario(&args.scenario)?;
    let mut flight = sc.flight;
    if let Some(n) = args.noise {
        if !(n.is_finite() && n >= 0.0) {
            return Err(Unusable(format!(
                "--noise must be a finite number >= 0, got {n}"
            )));
        }
        flight.noise_over_d = n;
    }
    if let Some(s) = args.seed {
        flight.seed = s;
    }
    let report = run_scenario(&sc, &flight, &args.out, &mut |l| println!("{l}"))
        .map_err(|e| format!("{}: {e}", args.scenario.display()))?;
    Ok(MissionReport {
        report,
        out: args.out.clone(),
    })
}

impl Report for MissionReport {
    /// The mission's guarantees held ([`RunReport::ok`]).
    fn passed(&self) -> bool {
        self.report.ok
    }
    fn print(&self) {
        println!(
            "  wrote {} files to {}",
            self.report.files.len(),
            self.out.display()
        );
    }
    fn json(&self) -> String {
        self.report.summary.to_string()
    }
}
