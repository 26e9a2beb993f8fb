//! `harness montecarlo [SCENARIO]`: Monte Carlo tube invariance — over random built-in
//! scenarios of a model ([`crate::experiments::montecarlo`]), or flying a scenario file's certified
//! plan with random true parameters, disturbances and initial errors
//! ([`crate::experiments`]), sharded and merged by `harness merge`.

use super::{load_scenario, Outcome, Report, Unusable};
use crate::experiments::montecarlo::{
    campaign, shipped_model, CampaignSummary, FloatKind, ModelKind,
};
use crate::experiments::{collision_campaign, wing_rock_campaign, PlanCampaign, Shard};
use host_planner::scenario::Problem;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Arguments of `harness montecarlo`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// A scenario file: fly its certified plan (random true parameters, disturbances,
    /// initial errors). Without it, `--model` flies random built-in scenarios.
    pub scenario: Option<PathBuf>,
    /// Model to fly (random built-in scenarios): `drag3d` or `wing-rock`.
    #[arg(long, value_parser = shipped_model, required_unless_present = "scenario")]
    pub model: Option<ModelKind>,
    /// Only the runs of shard I of K (`i mod K = I`), e.g. `--shard 0/4`; combine with
    /// `harness merge` (scenario campaigns).
    #[arg(long)]
    pub shard: Option<Shard>,
    /// Output folder of a scenario campaign (`montecarlo-I-of-K.json`, `.csv`).
    #[arg(long, default_value = "out/montecarlo")]
    pub out: PathBuf,
    /// Number of runs.
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    /// Campaign seed (run i uses ChaCha8 stream i of it).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Firmware float type.
    #[arg(long, value_enum, default_value = "f32")]
    pub float: FloatKind,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the summary as a JSON object on the last stdout line.
    #[arg(long)]
    pub json: bool,
}

/// A campaign's result.
pub enum CampaignReport {
    /// Random built-in scenarios of a model.
    BuiltIn(CampaignSummary),
    /// A scenario file's plan, one shard, written to `file` (and `.csv`).
    Scenario {
        /// The shard's campaign.
        campaign: PlanCampaign,
        /// Its JSON file.
        file: PathBuf,
    },
}

/// Runs the campaign (progress on stderr).
pub fn run(args: &Args) -> Outcome<CampaignReport> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .map_err(|e| format!("cannot set {t} threads: {e}"))?;
    }
    if let Some(path) = &args.scenario {
        return scenario_campaign(path, args);
    }
    let runs = args.runs;
    let done = AtomicUsize::new(0);
    let progress = || {
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        if !args.json && (n.is_multiple_of(100) || n == runs) {
            eprintln!("  {n}/{runs} runs");
        }
    };
    let model = args.model.unwrap_or(ModelKind::Drag3d);
    Ok(CampaignReport::BuiltIn(campaign(
        model, args.float, runs, args.seed, &progress,
    )?))
}

fn scenario_campaign(path: &Path, args: &Args) -> Outcome<CampaignReport> {
    let sc = load_scenario(path)?;
    let shard = args.shard.unwrap_or(Shard { index: 0, count: 1 });
    let mine = (0..args.runs)
        .filter(|i| i % shard.count == shard.index)
        .count() as u64;
    let bar = indicatif::ProgressBar::new(mine);
    if args.json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let tick = || bar.inc(1);
    let (runs, seed) = (args.runs, args.seed);
    let result = match &sc.problem {
        Problem::Collision(c) => collision_campaign(&sc.name, c, runs, seed, shard, &tick),
        Problem::WingRock(w) => wing_rock_campaign(&sc.name, w, runs, seed, shard, &tick),
    };
    bar.finish_and_clear();
    let campaign = result.map_err(|e| format!("{}: {e}", path.display()))?;
    let file = args.out.join(format!(
        "montecarlo-{}-of-{}.json",
        shard.index, shard.count
    ));
    write_campaign(&campaign, &file)?;
    Ok(CampaignReport::Scenario { campaign, file })
}

/// Writes a campaign's JSON and, beside it, its per-run CSV.
pub fn write_campaign(c: &PlanCampaign, json_path: &Path) -> Outcome<()> {
    let text = serde_json::to_string(c).map_err(|e| e.to_string())?;
    super::write_file(json_path, &text)?;
    crate::report::csvlog::write_rows(&json_path.with_extension("csv"), &c.per_run)
        .map_err(Unusable::from)
}

/// A campaign's summary lines.
pub fn print_campaign(c: &PlanCampaign) {
    println!(
        "Monte Carlo of {} (seed {}): {} of {} runs here (shards {:?}), {} adversarial",
        c.scenario,
        c.seed,
        c.per_run.len(),
        c.runs,
        c.shards
            .iter()
            .map(|s| format!("{}/{}", s.index, s.count))
            .collect::<Vec<_>>(),
        c.adversarial_runs
    );
    println!("  runs with a tube violation {}", c.runs_with_violations);
    println!(
        "  max |s|/Phi {:.4}, max |e|/Omega {:.4}",
        c.max_s_over_phi, c.max_err_over_omega
    );
    println!("  wall time {:.1} s", c.wall_seconds);
}

/// A campaign's JSON without its per-run rows (those are in the CSV).
pub fn summary_without_runs(c: &PlanCampaign) -> String {
    let mut v = serde_json::to_value(c).unwrap_or_default();
    if let Some(o) = v.as_object_mut() {
        o.remove("per_run");
    }
    v.to_string()
}

impl Report for CampaignReport {
    /// No run left its tube; built in, also no firmware error, no excluded truth and no
    /// growing box.
    fn passed(&self) -> bool {
        match self {
            Self::BuiltIn(s) => {
                s.violations == 0
                    && s.firmware_error_runs == 0
                    && s.smid_truth_excluded == 0
                    && s.smid_box_grew == 0
            }
            Self::Scenario { campaign, .. } => campaign.runs_with_violations == 0,
        }
    }
    fn print(&self) {
        match self {
            Self::BuiltIn(s) => {
                println!(
                    "Monte Carlo: {:?}, firmware in {:?}, seed {}",
                    s.model, s.float, s.seed
                );
                println!("  runs                     {}", s.runs);
                println!("  runs with a violation    {}", s.violations);
                println!("  max |s|/Phi              {:.4}", s.max_s_over_phi);
                println!("  max |e|/Omega            {:.4}", s.max_err_over_omega);
                println!("  max |de/dt|/(Phi+lam Om) {:.4}", s.max_rate_ratio);
                println!("  adversarial runs         {}", s.adversarial_runs);
                println!("  input-gain-uncertain     {}", s.input_gain_runs);
                println!("  firmware error runs      {}", s.firmware_error_runs);
                println!(
                    "  SMID truth excluded      {}  box grew {}  faults {}",
                    s.smid_truth_excluded, s.smid_box_grew, s.smid_faults
                );
                println!(
                    "  SMID LP iteration limits {}  max LP iterations/update {}",
                    s.smid_solver_limits, s.smid_max_lp_iterations
                );
                println!("  fine-grid points         {}", s.fine_points);
                println!("  wall time                {:.1} s", s.wall_seconds);
            }
            Self::Scenario { campaign, file } => {
                print_campaign(campaign);
                println!("  wrote {} and .csv", file.display());
            }
        }
    }
    fn json(&self) -> String {
        match self {
            Self::BuiltIn(s) => serde_json::to_string(s).unwrap_or_default(),
            Self::Scenario { campaign, .. } => summary_without_runs(campaign),
        }
    }
}
