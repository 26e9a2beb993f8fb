//! `harness reproduce ID|all`: regenerates thesis figures and tables
//! ([`crate::experiments::reproduce`]) into an output folder.

use super::{Outcome, Report, Unusable};
use crate::experiments::reproduce::{ids, reproduce, Context};
use std::path::PathBuf;

/// Arguments of `harness reproduce`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Which: fig-4-1, fig-4-2, fig-4-3, fig-4-4, table-4.2, fig-4-7, fig-4-8, fig-6-1 …
    /// fig-6-11, table-6.2, table-6.4, or `all`.
    pub id: String,
    /// Monte Carlo runs (the thesis: 1000).
    #[arg(long, default_value_t = 1000)]
    pub runs: usize,
    /// Seed (run i uses ChaCha8 stream i).
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Print the results as JSON on the last line.
    #[arg(long)]
    pub json: bool,
}

/// The items made, each with its numbers and whether its guarantees held.
pub struct ReproduceReport {
    failed: Vec<String>,
    results: serde_json::Map<String, serde_json::Value>,
}

/// Regenerates the items; their lines go to stdout as they are made.
pub fn run(args: &Args) -> Outcome<ReproduceReport> {
    if args.runs == 0 {
        return Err(Unusable("--runs must be at least 1".into()));
    }
    let chosen: Vec<&str> = match args.id.as_str() {
        "all" => ids().collect(),
        x if ids().any(|i| i == x) => vec![x],
        other => {
            return Err(Unusable(format!(
                "unknown id {other:?}; known: {} (or all)",
                ids().collect::<Vec<_>>().join(", ")
            )))
        }
    };
    let mut ctx = Context::new(&args.out, args.runs, args.seed);
    let mut report = ReproduceReport {
        failed: Vec::new(),
        results: serde_json::Map::new(),
    };
    for id in chosen {
        let o = reproduce(&mut ctx, id, &mut |l| println!("{l}"))?;
        if !o.ok {
            println!("  {id}: a guarantee FAILED (see above)");
            report.failed.push(id.into());
        }
        report.results.insert(id.into(), o.summary);
    }
    Ok(report)
}

impl Report for ReproduceReport {
    /// Every item's guarantees held.
    fn passed(&self) -> bool {
        self.failed.is_empty()
    }
    fn print(&self) {
        if !self.failed.is_empty() {
            println!("reproduce: guarantees failed in {}", self.failed.join(", "));
        }
    }
    fn json(&self) -> String {
        serde_json::Value::Object(self.results.clone()).to_string()
    }
}
