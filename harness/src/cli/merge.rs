//! `harness merge SHARD…`: combines the shard files of one scenario Monte Carlo campaign.

use super::montecarlo::{print_campaign, summary_without_runs, write_campaign};
use super::{Outcome, Report};
use crate::experiments::PlanCampaign;
use std::path::PathBuf;

/// Arguments of `harness merge`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The shards' JSON files.
    pub files: Vec<PathBuf>,
    /// The merged JSON (a CSV is written beside it).
    #[arg(long, default_value = "out/montecarlo/merged.json")]
    pub out: PathBuf,
    /// Print the merged summary as JSON on the last line.
    #[arg(long)]
    pub json: bool,
}

/// The merged campaign.
pub struct MergeReport {
    merged: PlanCampaign,
}

/// Reads, merges and writes the shards.
pub fn run(args: &Args) -> Outcome<MergeReport> {
    let mut parts = Vec::new();
    for f in &args.files {
        let text = std::fs::read_to_string(f).map_err(|e| format!("{}: {e}", f.display()))?;
        let part = serde_json::from_str::<PlanCampaign>(&text)
            .map_err(|e| format!("{}: not a campaign shard: {e}", f.display()))?;
        parts.push(part);
    }
    let merged = PlanCampaign::merge(parts)?;
    write_campaign(&merged, &args.out)?;
    Ok(MergeReport { merged })
}

impl Report for MergeReport {
    /// Every run of the campaign is there and none left its tube.
    fn passed(&self) -> bool {
        self.merged.runs_with_violations == 0 && self.merged.complete()
    }
    fn print(&self) {
        print_campaign(&self.merged);
        if !self.merged.complete() {
            println!(
                "  incomplete: {} of {} runs",
                self.merged.per_run.len(),
                self.merged.runs
            );
        }
    }
    fn json(&self) -> String {
        summary_without_runs(&self.merged)
    }
}
