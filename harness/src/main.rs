//! `harness` — the command-line front door of the DTMPC project.

use clap::{Parser, Subcommand, ValueEnum};
use harness::closed_loop::{run, LogRow, RunSummary};
use harness::csvlog::write_log;
use harness::montecarlo::{campaign, FloatKind, ModelKind};
use harness::scenarios::{demo, DEG};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

#[derive(Parser)]
#[command(
    name = "harness",
    version,
    about = "Host harness for the Dynamic Tube MPC firmware core"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    WingRock,
    Drag3d,
}

#[derive(Clone, Copy, ValueEnum)]
enum FloatArg {
    F32,
    F64,
}

#[derive(Clone, Copy, ValueEnum)]
enum LinkArg {
    Inproc,
    Qemu,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ClockArg {
    /// Time waits for the planner (deterministic).
    LockStep,
    /// The loop runs at `--speed` × wall-clock time; the planner runs on its own thread.
    Wall,
}

#[derive(Subcommand)]
enum Command {
    /// Built-in default scenario: wing rock flying a roll manoeuvre with SMID running.
    Demo {
        /// Folder for demo.csv and summary.json.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Firmware float type.
        #[arg(long, value_enum, default_value = "f32")]
        float: FloatArg,
        /// Print the summary as JSON on the last line.
        #[arg(long)]
        json: bool,
    },
    /// Monte Carlo tube-invariance campaign over random scenarios.
    Montecarlo {
        /// A scenario file: fly its certified plan (random true parameters, disturbances,
        /// initial errors). Without it, `--model` flies random built-in scenarios.
        scenario: Option<PathBuf>,
        /// Model to fly (random built-in scenarios).
        #[arg(long, value_enum, required_unless_present = "scenario")]
        model: Option<ModelArg>,
        /// Only the runs of shard I of K (`i mod K = I`), e.g. `--shard 0/4`; combine with
        /// `harness merge` (scenario campaigns).
        #[arg(long)]
        shard: Option<harness::experiments::Shard>,
        /// Output folder of a scenario campaign (`montecarlo-I-of-K.json`, `.csv`).
        #[arg(long, default_value = "out/montecarlo")]
        out: PathBuf,
        /// Number of runs.
        #[arg(long, default_value_t = 100)]
        runs: usize,
        /// Campaign seed (run i uses ChaCha8 stream i of it).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Firmware float type.
        #[arg(long, value_enum, default_value = "f32")]
        float: FloatArg,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Print the summary as a JSON object on the last stdout line.
        #[arg(long)]
        json: bool,
    },
    /// Combines shard files of one scenario Monte Carlo campaign.
    Merge {
        /// The shards' JSON files.
        files: Vec<PathBuf>,
        /// The merged JSON (a CSV is written beside it).
        #[arg(long, default_value = "out/montecarlo/merged.json")]
        out: PathBuf,
        /// Print the merged summary as JSON on the last line.
        #[arg(long)]
        json: bool,
    },
    /// Plan a scenario file (DTMPC/ADTMPC by SCP on Clarabel) and certify its tube.
    Plan {
        /// The scenario (TOML).
        scenario: PathBuf,
        /// Output folder for plan.csv and summary.json.
        #[arg(long, default_value = "out/plan")]
        out: PathBuf,
        /// Print summary.json's content as the last stdout line.
        #[arg(long)]
        json: bool,
    },
    /// Plan, fly host-in-the-loop, plot and summarise one scenario file (ADTMPC scenarios
    /// re-plan with the node's identified boxes; others fly their certified plan).
    Run {
        /// The scenario (TOML); its `[flight]` table sets noise, seed and link faults.
        scenario: PathBuf,
        /// Output folder (plan.csv, trace.csv, bounds.csv, summary.json, figures).
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Override `[flight].noise_over_d` (accelerometer noise bound as a multiple of D).
        #[arg(long)]
        noise: Option<f64>,
        /// Override `[flight].seed`.
        #[arg(long)]
        seed: Option<u64>,
        /// Print summary.json's content as the last stdout line.
        #[arg(long)]
        json: bool,
    },
    /// Host-in-the-loop ADTMPC: plant and planner talk to the controller node through frames
    /// only; the node's SMID bounds trigger re-plans (collision: minimum time; wing rock:
    /// bandwidth).
    Hil {
        /// The scenario (TOML): a minimum-time collision scenario or a wing-rock scenario.
        scenario: PathBuf,
        /// The node: `inproc` (firmware-core in this process) or `qemu` (the Cortex-M4F
        /// image under qemu-system-arm, built if needed; the run is then repeated in process
        /// and the two are compared).
        #[arg(long, value_enum, default_value = "inproc")]
        link: LinkArg,
        /// Host-link frame drop probability (both directions).
        #[arg(long, default_value_t = 0.0)]
        drop: f64,
        /// Host-link frame corruption probability (one byte XOR a non-zero mask).
        #[arg(long, default_value_t = 0.0)]
        corrupt: f64,
        /// Host-link frame duplication probability.
        #[arg(long, default_value_t = 0.0)]
        duplicate: f64,
        /// Host-link delay probability (1–20 control periods; frames may overtake).
        #[arg(long, default_value_t = 0.0)]
        delay: f64,
        /// Accelerometer noise bound as a multiple of D.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
        /// Seed (disturbance phases, sensor noise, link faults).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// `lock-step`: time waits for the planner; `wall`: the loop runs at `--speed` ×
        /// wall-clock time while the planner works on its own thread, and a re-plan that
        /// is not back in time for its first knot is discarded (`missed_switches`).
        #[arg(long, value_enum, default_value = "lock-step")]
        clock: ClockArg,
        /// Simulated seconds per wall-clock second (with `--clock wall`).
        #[arg(long)]
        speed: Option<f64>,
        /// Folder for summary.json.
        #[arg(long, default_value = "out/hil")]
        out: PathBuf,
        /// Print summary.json's content as the last stdout line.
        #[arg(long)]
        json: bool,
    },
    /// Regenerates a thesis figure or table into an output folder: figures as SVG + PNG,
    /// the plotted data as CSV, the numbers as JSON (thesis values beside ours).
    Reproduce {
        /// Which: fig-4-1, fig-4-2, fig-4-3, fig-4-4, table-4.2, fig-4-7, fig-4-8, fig-6-1 …
        /// fig-6-11, table-6.2, table-6.4, or `all`.
        id: String,
        /// Monte Carlo runs (the thesis: 1000).
        #[arg(long, default_value_t = 1000)]
        runs: usize,
        /// Seed (run i uses ChaCha8 stream i).
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Output folder.
        #[arg(long, default_value = "out/reproduce")]
        out: PathBuf,
        /// Print the results as JSON on the last line.
        #[arg(long)]
        json: bool,
    },
    /// Instruction counts, stack, flash and static RAM of the Cortex-M4F firmware under
    /// QEMU (`-icount shift=0`: instructions, not cycles).
    MeasureFirmware {
        /// Print the results as a JSON object on the last line.
        #[arg(long)]
        json: bool,
        /// Exit non-zero when a target is missed (by default only a failed measurement is).
        #[arg(long)]
        check_targets: bool,
    },
    /// C_d identification versus sensor noise (thesis Table 6.2): N = 0, D/2, D, 2D, 5D.
    SmidSweep {
        /// Run length (s).
        #[arg(long, default_value_t = 20.0)]
        duration: f64,
        /// Firmware float type.
        #[arg(long, value_enum, default_value = "f32")]
        float: FloatArg,
        /// Print the rows as a JSON array on the last line.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Demo { out, float, json } => run_demo(&out, float, json),
        Command::Run {
            scenario,
            out,
            noise,
            seed,
            json,
        } => run_command(&scenario, &out, noise, seed, json),
        Command::Plan {
            scenario,
            out,
            json,
        } => plan_command(&scenario, &out, json),
        Command::SmidSweep {
            duration,
            float,
            json,
        } => smid_sweep(duration, float, json),
        Command::Reproduce {
            id,
            runs,
            seed,
            out,
            json,
        } => match reproduce(&id, runs, seed, &out, json) {
            Ok(true) => std::process::ExitCode::SUCCESS,
            Ok(false) => std::process::ExitCode::FAILURE,
            Err(e) => {
                eprintln!("error: {e}");
                std::process::ExitCode::from(2)
            }
        },
        Command::MeasureFirmware {
            json,
            check_targets,
        } => match measure_firmware(json) {
            Ok(false) if check_targets => std::process::ExitCode::FAILURE,
            Ok(_) => std::process::ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                std::process::ExitCode::FAILURE
            }
        },
        Command::Hil {
            scenario,
            link,
            drop,
            corrupt,
            duplicate,
            delay,
            noise,
            seed,
            clock,
            speed,
            out,
            json,
        } => {
            let clock = match (clock, speed) {
                (ClockArg::LockStep, None) => harness::hil::Clock::LockStep,
                (ClockArg::LockStep, Some(_)) => {
                    eprintln!("error: --speed needs --clock wall");
                    return std::process::ExitCode::from(2);
                }
                (ClockArg::Wall, speed) => harness::hil::Clock::Wall {
                    speed: speed.unwrap_or(1.0),
                },
            };
            let faults = harness::link::FaultConfig {
                drop,
                corrupt,
                duplicate,
                delay,
                max_delay_ticks: 20,
                seed: seed.wrapping_mul(7919),
            };
            let opts = harness::missions::HilOptions {
                noise_over_d: noise,
                seed,
                faults,
                record_trace: matches!(link, LinkArg::Qemu),
                clock,
            };
            hil_command(&scenario, &opts, matches!(link, LinkArg::Qemu), &out, json)
        }
        Command::Merge { files, out, json } => merge_command(&files, &out, json),
        Command::Montecarlo {
            scenario,
            model,
            shard,
            out,
            runs,
            seed,
            float,
            threads,
            json,
        } => {
            if let Some(t) = threads {
                if let Err(e) = rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build_global()
                {
                    eprintln!("error: cannot set {t} threads: {e}");
                    return std::process::ExitCode::FAILURE;
                }
            }
            if let Some(path) = scenario {
                return scenario_montecarlo(&path, runs, seed, shard, &out, json);
            }
            let model = match model {
                Some(ModelArg::WingRock) => ModelKind::WingRock,
                Some(ModelArg::Drag3d) | None => ModelKind::Drag3d,
            };
            let float = match float {
                FloatArg::F32 => FloatKind::F32,
                FloatArg::F64 => FloatKind::F64,
            };
            let done = AtomicUsize::new(0);
            let progress = || {
                let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                if !json && (n.is_multiple_of(100) || n == runs) {
                    eprintln!("  {n}/{runs} runs");
                }
            };
            let s = campaign(model, float, runs, seed, &progress);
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
            if json {
                println!("{}", serde_json::to_string(&s).unwrap_or_default());
            }
            if s.violations == 0
                && s.firmware_error_runs == 0
                && s.smid_truth_excluded == 0
                && s.smid_box_grew == 0
            {
                std::process::ExitCode::SUCCESS
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

fn run_demo(out: &PathBuf, float: FloatArg, json: bool) -> std::process::ExitCode {
    let (sc, cfg) = demo();
    let mut rows: Vec<LogRow<1, 4>> = Vec::new();
    let start = std::time::Instant::now();
    let summary: RunSummary = match float {
        FloatArg::F32 => run::<f32, 1, 4, _, _>(sc, &cfg, |r| rows.push(r)),
        FloatArg::F64 => run::<f64, 1, 4, _, _>(sc, &cfg, |r| rows.push(r)),
    };
    let wall = start.elapsed().as_secs_f64();
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("error: cannot create {}: {e}", out.display());
        return std::process::ExitCode::FAILURE;
    }
    let csv_path = out.join("demo.csv");
    if let Err(e) = write_log(&csv_path, &rows) {
        eprintln!("error: cannot write {}: {e}", csv_path.display());
        return std::process::ExitCode::FAILURE;
    }
    let max_omega = rows.iter().map(|r| r.omega[0]).fold(0.0, f64::max);
    let max_err = rows
        .iter()
        .map(|r| (r.x.y[0] - r.r.y[0]).abs())
        .fold(0.0, f64::max);
    println!("DTMPC demo: wing rock, SPEC §8 roll manoeuvre (0 → 30° → −30° → 0), 12 s");
    println!("  controller 1 kHz ({} RK4 sub-steps), alpha = 10 (alpha_hi), D = 1 rad/s² sinusoid, N = 0.1 D", cfg.substeps);
    println!(
        "  tube check on {} fine-grid points: {} violations",
        summary.fine_points, summary.violations
    );
    println!(
        "  max |s|/Phi = {:.3}, max |e|/Omega = {:.3}",
        summary.max_s_over_phi, summary.max_err_over_omega
    );
    println!(
        "  max tracking error {:.2}° (bound Omega peaked at {:.2}°; requirement 10°)",
        max_err / DEG,
        max_omega / DEG
    );
    println!(
        "  RMS error {:.3}°, effort ∫u² dt = {:.1}",
        summary.rms_error / DEG,
        summary.effort
    );
    println!(
        "  SMID: {} updates, {} faults, {} solver limits, max {} LP iterations per update, truth always inside: {}",
        summary.smid_updates,
        summary.smid_faults,
        summary.smid_solver_limits,
        summary.smid_max_lp_iterations,
        summary.smid_truth_excluded == 0
    );
    let names = ["a1", "a2", "a3", "a4"];
    for (j, red) in summary.reduction().iter().enumerate() {
        println!(
            "    {} in [{:+.4}, {:+.4}]  (was [{:+.4}, {:+.4}], width reduced {:.1} %)",
            names[j],
            summary.theta_lo[j],
            summary.theta_hi[j],
            summary.theta_lo0[j],
            summary.theta_hi0[j],
            100.0 * red
        );
    }
    println!(
        "  wrote {} ({} rows); wall time {:.2} s",
        csv_path.display(),
        rows.len(),
        wall
    );
    let json_text = serde_json::to_string(&summary).unwrap_or_default();
    if let Err(e) = std::fs::write(out.join("summary.json"), &json_text) {
        eprintln!("error: cannot write summary.json: {e}");
        return std::process::ExitCode::FAILURE;
    }
    if json {
        println!("{json_text}");
    }
    if summary.inside() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

fn smid_sweep(duration: f64, float: FloatArg, json: bool) -> std::process::ExitCode {
    let rows = harness::experiments::table_6_2(duration, matches!(float, FloatArg::F64));
    print_table_6_2(duration, &rows);
    if json {
        println!("{}", serde_json::to_string(&rows).unwrap_or_default());
    }
    if rows.iter().all(|r| r.sound) {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

fn print_table_6_2(duration: f64, rows: &[harness::experiments::NoiseRow]) {
    println!("C_d identification, {duration} s, true C_d = 0.15, box [0, 0.5] (thesis Table 6.2)");
    println!("{}", harness::experiments::NoiseRow::HEADER);
    for r in rows {
        println!("{}", r.line());
    }
}

/// Loads a scenario file; a bad one prints the error (file, key, reason) and gives exit 2.
fn load_scenario(
    path: &std::path::Path,
) -> Result<host_planner::scenario::Scenario, std::process::ExitCode> {
    host_planner::scenario::Scenario::load(path).map_err(|e| {
        eprintln!("error: {e}");
        std::process::ExitCode::from(2)
    })
}

fn plan_command(
    path: &std::path::Path,
    out: &std::path::Path,
    json: bool,
) -> std::process::ExitCode {
    let sc = match load_scenario(path) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let planned = match host_planner::planning::plan_scenario(
        &sc,
        &host_planner::scp::ScpSettings::default(),
        |l| println!("  {l}"),
    ) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return std::process::ExitCode::from(2);
        }
    };
    let plan = &planned.plan;
    if let Some(px) = &planned.proximity {
        println!(
            "  within 1 m of obstacles ({} knots) / open ({}): mean planar alpha {:.3} / {:.3}, mean speed {:.3} / {:.3} m/s",
            px.knots_near, px.knots_open, px.mean_alpha_near, px.mean_alpha_open,
            px.mean_speed_near, px.mean_speed_open
        );
    }
    if let Err(e) = std::fs::create_dir_all(out) {
        eprintln!("error: cannot create {}: {e}", out.display());
        return std::process::ExitCode::FAILURE;
    }
    if let Err(e) = harness::csvlog::write_plan(&out.join("plan.csv"), plan) {
        eprintln!("error: cannot write plan.csv: {e}");
        return std::process::ExitCode::FAILURE;
    }
    let text = planned.summary(&sc).to_string();
    if let Err(e) = std::fs::write(out.join("summary.json"), &text) {
        eprintln!("error: cannot write summary.json: {e}");
        return std::process::ExitCode::FAILURE;
    }
    println!(
        "plan {}: {:?}, certified {}",
        sc.name, plan.status, plan.certificate.certified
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
    println!(
        "  wrote {} and summary.json",
        out.join("plan.csv").display()
    );
    if json {
        println!("{text}");
    }
    if planned.certified() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

fn run_command(
    path: &std::path::Path,
    out: &std::path::Path,
    noise: Option<f64>,
    seed: Option<u64>,
    json: bool,
) -> std::process::ExitCode {
    let sc = match load_scenario(path) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let mut flight = sc.flight;
    if let Some(n) = noise {
        if !(n.is_finite() && n >= 0.0) {
            eprintln!("error: --noise must be a finite number >= 0, got {n}");
            return std::process::ExitCode::from(2);
        }
        flight.noise_over_d = n;
    }
    if let Some(s) = seed {
        flight.seed = s;
    }
    match harness::mission_run::run_scenario(&sc, &flight, out, &mut |l| println!("{l}")) {
        Ok(r) => {
            println!("  wrote {} files to {}", r.files.len(), out.display());
            if json {
                println!("{}", r.summary);
            }
            if r.ok {
                std::process::ExitCode::SUCCESS
            } else {
                std::process::ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            std::process::ExitCode::FAILURE
        }
    }
}

fn hil_on(
    sc: &host_planner::scenario::Scenario,
    opts: &harness::missions::HilOptions,
    site: harness::missions::NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<harness::hil::HilSummary, String> {
    harness::missions::scenario_hil(sc, opts, site, log).map(|r| r.summary)
}

/// The QEMU run, the in-process run of the same scenario and seed, and how they agree.
fn hil_qemu(
    sc: &host_planner::scenario::Scenario,
    opts: &harness::missions::HilOptions,
    log: impl FnMut(&str),
) -> Result<(harness::hil::HilSummary, serde_json::Value), String> {
    let (bin, d) = match (&sc.collision, &sc.wing_rock) {
        (Some(c), _) => ("node_drag3d", c.disturbance_bound),
        (_, Some(w)) => ("node_wing_rock", w.disturbance_bound),
        _ => return Err("no problem table".into()),
    };
    let elf = harness::qemu::build_image(bin, opts.noise_over_d * d)?;
    let mut q = harness::qemu::QemuLink::start(&elf, &[], std::time::Duration::from_secs(10))?;
    let qemu = hil_on(sc, opts, harness::missions::NodeSite::External(&mut q), log)?;
    let stack = q.stack_high_water()?;
    drop(q);
    let inproc = hil_on(sc, opts, harness::missions::NodeSite::InProcess, |_| {})?;
    let agreement = harness::hil::compare(&qemu, &inproc);
    let fp = harness::elf::footprint(&elf)?;
    println!(
        "  QEMU vs in-process f32 over {} periods: max |du| {:.3e}, max |dy| {:.3e}, max |dydot| {:.3e}, bit-identical {}, same plans {}",
        agreement.periods,
        agreement.max_command_difference,
        agreement.max_output_difference,
        agreement.max_rate_difference,
        agreement.bit_identical,
        agreement.same_plans
    );
    println!(
        "  image {}: flash {} B, static RAM {} B, stack high-water {} B over the run",
        elf.display(),
        fp.flash,
        fp.static_ram,
        stack
    );
    let extra = serde_json::json!({
        "link": "qemu",
        "agreement": agreement,
        "in_process": {"violations": inproc.violations, "replans": inproc.replans, "final_theta_lo": inproc.final_theta_lo, "final_theta_hi": inproc.final_theta_hi, "wall_seconds": inproc.wall_seconds},
        "image": {"path": elf.display().to_string(), "flash": fp.flash, "static_ram": fp.static_ram, "stack_high_water": stack},
    });
    Ok((qemu, extra))
}

fn hil_command(
    path: &std::path::Path,
    opts: &harness::missions::HilOptions,
    qemu: bool,
    out: &std::path::Path,
    json: bool,
) -> std::process::ExitCode {
    let sc = match load_scenario(path) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let log = |line: &str| println!("  {line}");
    let result = if qemu {
        hil_qemu(&sc, opts, log)
    } else {
        hil_on(&sc, opts, harness::missions::NodeSite::InProcess, log)
            .map(|s| (s, serde_json::json!({"link": "inproc"})))
    };
    let (s, extra) = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return std::process::ExitCode::from(2);
        }
    };
    println!(
        "host-in-the-loop {}: {:.2} s simulated in {:.2} s ({:.2} s planning)",
        sc.name, s.sim_seconds, s.wall_seconds, s.planning_seconds
    );
    println!(
        "  real-time factor {:.1}x overall, {:.1}x without planning",
        s.realtime_factor, s.realtime_factor_without_planning
    );
    println!(
        "  tube violations {}, collisions {}, missing commands {}",
        s.violations, s.collisions, s.missing_commands
    );
    if let Some(speed) = s.speed {
        println!(
            "  wall clock at {speed}x: missed switches {}, late periods {}, max lag {:.2} ms",
            s.missed_switches, s.late_periods, s.max_lag_ms
        );
    }
    println!(
        "  re-plan latency (ms) {:.0?}, arrivals (s) {:.3?}",
        s.replan_latency_ms, s.arrivals
    );
    println!(
        "  parameter box [{:?}, {:?}] (truth {:?}, always inside: {})",
        s.final_theta_lo, s.final_theta_hi, s.true_theta, s.truth_always_inside
    );
    for p in &s.plans {
        println!(
            "  plan {:>2}: from {:7.3} s to {:7.3} s (replaces an end at {:7.3} s), box {:?}..{:?}, {:.0} ms: {}",
            p.plan, p.t_start, p.t_end, p.replaced_end, p.theta_lo, p.theta_hi, p.solve_ms, p.outcome
        );
    }
    println!(
        "  frames sent {} ({} on the bus), rejected {}, accepted corrupt {}, retransmissions {}",
        s.frames_sent,
        s.bus_frames,
        s.frames_rejected,
        s.accepted_corrupt_frames,
        s.retransmissions
    );
    println!("  link down {:?}", s.link_down);
    println!("  link up   {:?}", s.link_up);
    println!("  nacks {:?}, faults {:?}", s.nacks, s.faults);
    if let Some(b) = s.node_static_bytes {
        println!("  node static memory {b} bytes");
    }
    let mut value = serde_json::to_value(&s).unwrap_or_default();
    if let (Some(obj), Some(more)) = (value.as_object_mut(), extra.as_object()) {
        for (k, v) in more {
            obj.insert(k.clone(), v.clone());
        }
    }
    let text = value.to_string();
    if let Err(e) =
        std::fs::create_dir_all(out).and_then(|_| std::fs::write(out.join("summary.json"), &text))
    {
        eprintln!(
            "error: cannot write {}: {e}",
            out.join("summary.json").display()
        );
        return std::process::ExitCode::FAILURE;
    }
    if json {
        println!("{text}");
    }
    if s.violations == 0
        && s.collisions == 0
        && s.accepted_corrupt_frames == 0
        && s.truth_always_inside
    {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

/// Kernel targets (firmware issue): (key, limit).
const KERNEL_TARGETS: [(&str, u64); 2] = [
    ("control_step_wing_rock", 2_000),
    ("control_step_drag3d", 2_000),
];

/// Per node image: the mission it flies for its session, and its targets (instructions
/// under QEMU): command latency, worst control period, worst SMID update.
const IMAGES: [(&str, &str, u64, u64, u64); 2] = [
    // Wing rock at 1 kHz: half of a period at 168 MHz is 84,000 cycles.
    (
        "node_wing_rock",
        "scenarios/wing-rock-dtmpc.toml",
        10_000,
        84_000,
        100_000,
    ),
    // Collision at 500 Hz: half of a period at 168 MHz is 168,000 cycles.
    (
        "node_drag3d",
        "scenarios/adtmpc-min-time.toml",
        10_000,
        168_000,
        10_000,
    ),
];

/// Runs the measurements; `Ok(true)` when every target is met.
fn measure_firmware(json: bool) -> Result<bool, String> {
    use harness::qemu::{build_image, run_measurement};
    let timeout = std::time::Duration::from_secs(120);
    let elf = build_image("measure", 0.0)?;
    let counts = run_measurement(&elf, timeout)?;
    let get = |k: &str| counts.iter().find(|(n, _)| n == k).map(|(_, v)| *v);
    println!("firmware measurements under QEMU mps2-an386 (Cortex-M4F), -icount shift=0:");
    println!("instruction counts (not cycles), release build: opt-level 2, fat LTO, codegen-units 1, f32");
    let mut ok = true;
    let verdict = |v: u64, limit: u64, ok: &mut bool| {
        if v <= limit {
            format!("  (target ≤ {limit}: met)")
        } else {
            *ok = false;
            format!("  (target ≤ {limit}: MISSED)")
        }
    };
    println!("kernels (synthetic workloads, firmware/src/bin/measure.rs):");
    for (k, v) in &counts {
        if k.starts_with("stack") {
            continue;
        }
        let target = KERNEL_TARGETS.iter().find(|(n, _)| n == k);
        let note = target.map_or(String::new(), |(_, limit)| verdict(*v, *limit, &mut ok));
        println!("  {k:<34} {v:>10}{note}");
    }
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut images = serde_json::Map::new();
    for (bin, scenario, latency_max, period_max, smid_max) in IMAGES {
        let e = build_image(bin, 0.0)?;
        let fp = harness::elf::footprint(&e)?;
        let session = harness::firmware_timing::mission_session(bin, &root.join(scenario))?;
        let stack = session.stack_high_water;
        let total = fp.static_ram as u64 + u64::from(stack);
        let ram_ok = total <= 16 * 1024;
        let flash_ok = fp.flash <= 64 * 1024;
        ok &= ram_ok && flash_ok && fp.panic_symbols.is_empty();
        println!(
            "image {bin}: mission {} ({} periods, {} re-plans, {} SMID updates)",
            session.scenario, session.periods, session.replans, session.smid_updates
        );
        let spread =
            |name: &str, s: &harness::firmware_timing::Spread, limit: u64, ok: &mut bool| {
                println!(
                    "  {name:<34} median {:>7}, p99 {:>7}, max {:>7}{}",
                    s.median,
                    s.p99,
                    s.max,
                    verdict(s.max, limit, ok)
                );
            };
        spread(
            "command latency",
            &session.command_latency,
            latency_max,
            &mut ok,
        );
        spread(
            "control period (all work)",
            &session.period,
            period_max,
            &mut ok,
        );
        spread(
            "SMID update (all its periods)",
            &session.smid_update,
            smid_max,
            &mut ok,
        );
        println!(
            "  flash {:>6} B (≤ 65536: {}), static RAM {:>5} B + peak stack {:>5} B = {:>5} B (≤ 16384: {}), panic symbols: {}",
            fp.flash,
            if flash_ok { "met" } else { "MISSED" },
            fp.static_ram,
            stack,
            total,
            if ram_ok { "met" } else { "MISSED" },
            if fp.panic_symbols.is_empty() { "none".to_string() } else { fp.panic_symbols.join(", ") }
        );
        images.insert(bin.into(), serde_json::json!({
            "flash": fp.flash, "static_ram": fp.static_ram, "peak_stack": stack,
            "static_ram_plus_stack": total, "panic_symbols": fp.panic_symbols, "sections": fp.sections,
            "session": session,
            "command_latency_max_instructions": session.command_latency.max,
            "period_max_instructions": session.period.max,
            "smid_update_instructions": session.smid_update,
            "targets": {"command_latency_max": latency_max, "period_max": period_max, "smid_update_max": smid_max},
        }));
    }
    if let (Some(s), Some(sz)) = (get("stack_peak"), get("stack_size")) {
        println!("  measurement image peak stack {s} B (all kernels, node and buffers on its stack; region {sz} B)");
    }
    println!("clock assumption: 168 MHz and one cycle per instruction; an FPU divide or square root is 14 cycles, so a part needs headroom over these counts");
    if json {
        let counts: serde_json::Map<String, serde_json::Value> = counts
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect();
        println!(
            "{}",
            serde_json::json!({"unit": "instructions under QEMU -icount shift=0", "profile": "opt-level 2, lto fat, codegen-units 1", "counts": counts, "images": images, "targets_met": ok})
        );
    }
    Ok(ok)
}

/// Regenerates `id` (or `all`) into `out`; `Ok(false)` when a guarantee failed.
fn reproduce(
    id: &str,
    runs: usize,
    seed: u64,
    out: &std::path::Path,
    json: bool,
) -> Result<bool, String> {
    use harness::reproduce::{Context, IDS};
    if runs == 0 {
        return Err("--runs must be at least 1".into());
    }
    let chosen: Vec<&str> = match id {
        "all" => IDS.to_vec(),
        x if IDS.contains(&x) => vec![x],
        other => {
            return Err(format!(
                "unknown id {other:?}; known: {} (or all)",
                IDS.join(", ")
            ))
        }
    };
    let mut ctx = Context::new(out, runs, seed);
    let mut ok = true;
    let mut results = serde_json::Map::new();
    for id in chosen {
        let o = harness::reproduce::reproduce(&mut ctx, id, &mut |l| println!("{l}"))?;
        if !o.ok {
            println!("  {id}: a guarantee FAILED (see above)");
        }
        ok &= o.ok;
        results.insert(id.into(), o.summary);
    }
    if json {
        println!("{}", serde_json::Value::Object(results));
    }
    Ok(ok)
}

fn write_campaign(
    c: &harness::experiments::PlanCampaign,
    json_path: &std::path::Path,
) -> Result<(), String> {
    if let Some(dir) = json_path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    std::fs::write(
        json_path,
        serde_json::to_string(c).map_err(|e| e.to_string())?,
    )
    .map_err(|e| format!("{}: {e}", json_path.display()))?;
    harness::csvlog::write_rows(&json_path.with_extension("csv"), &c.per_run)
}

fn print_campaign(c: &harness::experiments::PlanCampaign) {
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

fn scenario_montecarlo(
    path: &std::path::Path,
    runs: usize,
    seed: u64,
    shard: Option<harness::experiments::Shard>,
    out: &std::path::Path,
    json: bool,
) -> std::process::ExitCode {
    let sc = match load_scenario(path) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let shard = shard.unwrap_or(harness::experiments::Shard { index: 0, count: 1 });
    let mine = (0..runs).filter(|i| i % shard.count == shard.index).count() as u64;
    let bar = indicatif::ProgressBar::new(mine);
    if json {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let tick = || bar.inc(1);
    let result = match (&sc.collision, &sc.wing_rock) {
        (Some(c), _) => {
            harness::experiments::collision_campaign(&sc.name, c, runs, seed, shard, &tick)
        }
        (_, Some(w)) => {
            harness::experiments::wing_rock_campaign(&sc.name, w, runs, seed, shard, &tick)
        }
        _ => Err("no problem table".into()),
    };
    bar.finish_and_clear();
    let campaign = match result {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {}: {e}", path.display());
            return std::process::ExitCode::from(2);
        }
    };
    print_campaign(&campaign);
    let file = out.join(format!(
        "montecarlo-{}-of-{}.json",
        shard.index, shard.count
    ));
    if let Err(e) = write_campaign(&campaign, &file) {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    println!("  wrote {} and .csv", file.display());
    if json {
        let mut v = serde_json::to_value(&campaign).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("per_run");
        }
        println!("{v}");
    }
    if campaign.runs_with_violations == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}

fn merge_command(files: &[PathBuf], out: &std::path::Path, json: bool) -> std::process::ExitCode {
    let mut parts = Vec::new();
    for f in files {
        let text = match std::fs::read_to_string(f) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("error: {}: {e}", f.display());
                return std::process::ExitCode::from(2);
            }
        };
        match serde_json::from_str::<harness::experiments::PlanCampaign>(&text) {
            Ok(p) => parts.push(p),
            Err(e) => {
                eprintln!("error: {}: not a campaign shard: {e}", f.display());
                return std::process::ExitCode::from(2);
            }
        }
    }
    let merged = match harness::experiments::PlanCampaign::merge(parts) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return std::process::ExitCode::from(2);
        }
    };
    print_campaign(&merged);
    if !merged.complete() {
        println!(
            "  incomplete: {} of {} runs",
            merged.per_run.len(),
            merged.runs
        );
    }
    if let Err(e) = write_campaign(&merged, out) {
        eprintln!("error: {e}");
        return std::process::ExitCode::FAILURE;
    }
    if json {
        let mut v = serde_json::to_value(&merged).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.remove("per_run");
        }
        println!("{v}");
    }
    if merged.runs_with_violations == 0 && merged.complete() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}
