//! `harness demo`: the built-in default scenario — wing rock flying SPEC §8's roll
//! manoeuvre with SMID running; writes `demo.csv` and `summary.json`.

use super::{write_file, FloatKind, Outcome, Report};
use crate::report::csvlog::write_log;
use crate::sim::closed_loop::{run as fly, LogRow, RunSummary};
use crate::sim::scenarios::{demo, DEG};
use std::path::PathBuf;

/// Arguments of `harness demo`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Folder for demo.csv and summary.json.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Firmware float type.
    #[arg(long, value_enum, default_value = "f32")]
    pub float: FloatKind,
    /// Print the summary as JSON on the last line.
    #[arg(long)]
    pub json: bool,
}

/// The demo's run.
pub struct DemoReport {
    summary: RunSummary,
    substeps: usize,
    max_omega: f64,
    max_err: f64,
    csv: PathBuf,
    rows: usize,
    wall: f64,
    json: String,
}

/// Flies the demo and writes its files.
pub fn run(args: &Args) -> Outcome<DemoReport> {
    let (sc, cfg) = demo();
    let mut rows: Vec<LogRow<1, 4>> = Vec::new();
    let start = std::time::Instant::now();
    let summary: RunSummary = match args.float {
        FloatKind::F32 => fly::<f32, 1, 4, _, _>(sc, &cfg, |r| rows.push(r)),
        FloatKind::F64 => fly::<f64, 1, 4, _, _>(sc, &cfg, |r| rows.push(r)),
    };
    let wall = start.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out)
        .map_err(|e| format!("cannot create {}: {e}", args.out.display()))?;
    let csv = args.out.join("demo.csv");
    write_log(&csv, &rows).map_err(|e| format!("cannot write {}: {e}", csv.display()))?;
    let json = serde_json::to_string(&summary).unwrap_or_default();
    write_file(&args.out.join("summary.json"), &json)?;
    Ok(DemoReport {
        max_omega: rows.iter().map(|r| r.omega[0]).fold(0.0, f64::max),
        max_err: rows
            .iter()
            .map(|r| (r.x.y[0] - r.r.y[0]).abs())
            .fold(0.0, f64::max),
        summary,
        substeps: cfg.substeps,
        csv,
        rows: rows.len(),
        wall,
        json,
    })
}

impl Report for DemoReport {
    /// The tube held and the firmware never erred.
    fn passed(&self) -> bool {
        self.summary.inside()
    }
    fn print(&self) {
        let s = &self.summary;
        println!("DTMPC demo: wing rock, SPEC §8 roll manoeuvre (0 → 30° → −30° → 0), 12 s");
        println!("  controller 1 kHz ({} RK4 sub-steps), alpha = 10 (alpha_hi), D = 1 rad/s² sinusoid, N = 0.1 D", self.substeps);
        println!(
            "  tube check on {} fine-grid points: {} violations",
            s.fine_points, s.violations
        );
        println!(
            "  max |s|/Phi = {:.3}, max |e|/Omega = {:.3}",
            s.max_s_over_phi, s.max_err_over_omega
        );
        println!(
            "  max tracking error {:.2}° (bound Omega peaked at {:.2}°; requirement 10°)",
            self.max_err / DEG,
            self.max_omega / DEG
        );
        println!(
            "  RMS error {:.3}°, effort ∫u² dt = {:.1}",
            s.rms_error / DEG,
            s.effort
        );
        println!(
            "  SMID: {} updates, {} faults, {} solver limits, max {} LP iterations per update, truth always inside: {}",
            s.smid_updates,
            s.smid_faults,
            s.smid_solver_limits,
            s.smid_max_lp_iterations,
            s.smid_truth_excluded == 0
        );
        let names = ["a1", "a2", "a3", "a4"];
        for (j, red) in s.reduction().iter().enumerate() {
            println!(
                "    {} in [{:+.4}, {:+.4}]  (was [{:+.4}, {:+.4}], width reduced {:.1} %)",
                names[j],
                s.theta_lo[j],
                s.theta_hi[j],
                s.theta_lo0[j],
                s.theta_hi0[j],
                100.0 * red
            );
        }
        println!(
            "  wrote {} ({} rows); wall time {:.2} s",
            self.csv.display(),
            self.rows,
            self.wall
        );
    }
    fn json(&self) -> String {
        self.json.clone()
    }
}
