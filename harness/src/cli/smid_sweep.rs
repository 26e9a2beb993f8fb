//! `harness smid-sweep`: `C_d` identification versus sensor noise (thesis Table 6.2):
//! `N = 0, D/2, D, 2D, 5D`.

use super::{FloatKind, Outcome, Report};
use crate::experiments::{table_6_2, NoiseRow};

/// Arguments of `harness smid-sweep`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Run length (s).
    #[arg(long, default_value_t = 20.0)]
    pub duration: f64,
    /// Firmware float type.
    #[arg(long, value_enum, default_value = "f32")]
    pub float: FloatKind,
    /// Print the rows as a JSON array on the last line.
    #[arg(long)]
    pub json: bool,
}

/// Table 6.2's rows.
pub struct SweepReport {
    duration: f64,
    rows: Vec<NoiseRow>,
}

/// Runs the sweep.
pub fn run(args: &Args) -> Outcome<SweepReport> {
    Ok(SweepReport {
        duration: args.duration,
        rows: table_6_2(args.duration, args.float),
    })
}

impl Report for SweepReport {
    /// Every row's box kept the truth.
    fn passed(&self) -> bool {
        self.rows.iter().all(|r| r.sound)
    }
    fn print(&self) {
        println!(
            "C_d identification, {} s, true C_d = 0.15, box [0, 0.5] (thesis Table 6.2)",
            self.duration
        );
        println!("{}", NoiseRow::HEADER);
        for r in &self.rows {
            println!("{}", r.line());
        }
    }
    fn json(&self) -> String {
        serde_json::to_string(&self.rows).unwrap_or_default()
    }
}
