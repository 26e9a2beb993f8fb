//! `harness fly SCENARIO`: plans a scenario file and flies its certified plan once, closed
//! loop, with the firmware core in `f32` or `f64` ([`crate::experiments::flight`]); writes
//! `trace.csv` (every logged control period, full precision) and `summary.json`.

use super::{load_scenario, write_file, Outcome, Report};
use crate::experiments::flight::{fly_plan, trace_rows, FlightRecord, FlightSpec};
use crate::experiments::montecarlo::FloatKind;
use crate::sim::disturbance::DisturbanceKind;
use host_planner::planning::plan_scenario;
use host_planner::scp::ScpSettings;
use serde_json::json;
use std::path::PathBuf;

/// Arguments of `harness fly`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The scenario (TOML); the truth is its `[truth]` table.
    pub scenario: PathBuf,
    /// The firmware core's float type.
    #[arg(long, value_enum, default_value = "f32")]
    pub float: FloatKind,
    /// The disturbance: zero, constant, sinusoid (0.5 Hz), uniform, white-noise, bang-bang
    /// or sign-of-s (the adversary `D·sign(s)`); bound `D` of the scenario.
    #[arg(long, default_value = "sinusoid", value_parser = DisturbanceKind::named)]
    pub disturbance: DisturbanceKind,
    /// Accelerometer noise bound as a multiple of `D`.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Seed of the disturbance and the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Log every control period (default: the problem's logging rate).
    #[arg(long)]
    pub every_period: bool,
    /// Output folder for trace.csv and summary.json.
    #[arg(long, default_value = "out/fly")]
    pub out: PathBuf,
    /// Print summary.json's content as the last stdout line.
    #[arg(long)]
    pub json: bool,
}

/// A flight and where it was written (`record` is `None` when the plan was not certified:
/// nothing is flown, exit 1).
pub struct FlyReport {
    name: String,
    status: host_planner::plan::PlanStatus,
    record: Option<FlightRecord>,
    json: String,
    out: PathBuf,
}

/// Plans, flies and writes the files.
pub fn run(args: &Args) -> Outcome<FlyReport> {
    let sc = load_scenario(&args.scenario)?;
    let planned =
        plan_scenario(&sc, &ScpSettings::default(), |_| {}).map_err(crate::Error::from)?;
    let spec = FlightSpec {
        float: args.float,
        disturbance: args.disturbance,
        noise_over_d: args.noise,
        seed: args.seed,
        truth: None,
        every_period: args.every_period,
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let record = if planned.certified() {
        let record = fly_plan(&sc, &planned.plan, &spec)?;
        let (header, rows) = trace_rows(&record.trace);
        crate::report::csvlog::write_table(&args.out.join("trace.csv"), &header, &rows)?;
        Some(record)
    } else {
        None
    };
    let json = json!({
        "scenario": sc.name,
        "flight": spec,
        "plan": planned.summary(&sc),
        "flown": record.is_some(),
        "run": record.as_ref().map(|r| &r.summary),
    })
    .to_string();
    write_file(&args.out.join("summary.json"), &json)?;
    Ok(FlyReport {
        name: sc.name,
        status: planned.plan.status.clone(),
        record,
        json,
        out: args.out.clone(),
    })
}

impl Report for FlyReport {
    /// A certified plan was flown with no fine-grid tube violation, no firmware error, and
    /// SMID never excluded the truth.
    fn passed(&self) -> bool {
        self.record.as_ref().is_some_and(|r| {
            let s = &r.summary;
            s.violations == 0 && s.firmware_errors == 0 && s.smid_truth_excluded == 0
        })
    }
    fn print(&self) {
        let Some(record) = &self.record else {
            println!(
                "fly {}: no certified plan ({}); nothing flown",
                self.name, self.status
            );
            println!("  wrote {}/summary.json", self.out.display());
            return;
        };
        let s = &record.summary;
        println!(
            "fly {}: {} logged periods, {} fine-grid points, violations {}",
            self.name, record.trace.rows, s.fine_points, s.violations
        );
        println!(
            "  max |s|/Phi {:.4}, max |e|/Omega {:.4}, max rate ratio {:.4}",
            s.max_s_over_phi, s.max_err_over_omega, s.max_rate_ratio
        );
        println!(
            "  SMID: {} updates, box {:?}..{:?} -> {:?}..{:?}, truth excluded {} times",
            s.smid_updates, s.theta_lo0, s.theta_hi0, s.theta_lo, s.theta_hi, s.smid_truth_excluded
        );
        println!("  wrote {}/trace.csv and summary.json", self.out.display());
    }
    fn json(&self) -> String {
        self.json.clone()
    }
}
