//! `harness hil SCENARIO`: host-in-the-loop ADTMPC — plant and planner talk to the
//! controller node through frames only; the node's SMID bounds trigger re-plans
//! (collision: minimum time; wing rock: bandwidth). With `--link qemu` the node is the
//! Cortex-M4F image under QEMU, and the run is repeated in process and compared.

use super::{load_scenario, write_file, Outcome, Report, Unusable};
use crate::hil::missions::{scenario_hil, HilOptions, NodeSite};
use crate::hil::{Clock, HilSummary};
use host_planner::scenario::{Problem, Scenario};
use std::path::PathBuf;

/// Where the node runs.
#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
pub enum LinkArg {
    /// firmware-core in this process.
    Inproc,
    /// The Cortex-M4F image under qemu-system-arm.
    Qemu,
}

/// How time passes.
#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
pub enum ClockArg {
    /// Time waits for the planner (deterministic).
    LockStep,
    /// The loop runs at `--speed` × wall-clock time; the planner runs on its own thread.
    Wall,
}

/// Arguments of `harness hil`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// The scenario (TOML): a minimum-time collision scenario or a wing-rock scenario.
    pub scenario: PathBuf,
    /// The node: `inproc` (firmware-core in this process) or `qemu` (the Cortex-M4F
    /// image under qemu-system-arm, built if needed; the run is then repeated in process
    /// and the two are compared).
    #[arg(long, value_enum, default_value = "inproc")]
    pub link: LinkArg,
    /// Host-link frame drop probability (both directions).
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Host-link frame corruption probability (one byte XOR a non-zero mask).
    #[arg(long, default_value_t = 0.0)]
    pub corrupt: f64,
    /// Host-link frame duplication probability.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate: f64,
    /// Host-link delay probability (1–20 control periods; frames may overtake).
    #[arg(long, default_value_t = 0.0)]
    pub delay: f64,
    /// Accelerometer noise bound as a multiple of D.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Seed (disturbance phases, sensor noise, link faults).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// `lock-step`: time waits for the planner; `wall`: the loop runs at `--speed` ×
    /// wall-clock time while the planner works on its own thread, and a re-plan that
    /// is not back in time for its first knot is discarded (`missed_switches`).
    #[arg(long, value_enum, default_value = "lock-step")]
    pub clock: ClockArg,
    /// Simulated seconds per wall-clock second (with `--clock wall`).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Folder for summary.json.
    #[arg(long, default_value = "out/hil")]
    pub out: PathBuf,
    /// Print summary.json's content as the last stdout line.
    #[arg(long)]
    pub json: bool,
}

impl Args {
    /// The run's options (`--speed` needs `--clock wall`).
    pub fn options(&self) -> Outcome<HilOptions> {
        let clock = match (self.clock, self.speed) {
            (ClockArg::LockStep, None) => Clock::LockStep,
            (ClockArg::LockStep, Some(_)) => {
                return Err(Unusable("--speed needs --clock wall".into()))
            }
            (ClockArg::Wall, speed) => Clock::Wall {
                speed: speed.unwrap_or(1.0),
            },
        };
        let opts = HilOptions {
            noise_over_d: self.noise,
            seed: self.seed,
            faults: crate::link::FaultConfig {
                drop: self.drop,
                corrupt: self.corrupt,
                duplicate: self.duplicate,
                delay: self.delay,
                max_delay_ticks: 20,
                seed: self.seed.wrapping_mul(7919),
            },
            record_trace: self.link == LinkArg::Qemu,
            clock,
        };
        // Checked before anything is built (a QEMU image, say).
        opts.check()?;
        Ok(opts)
    }
}

/// The run's summary (with the QEMU comparison when the node ran there).
pub struct HilReport {
    name: String,
    summary: HilSummary,
    json: String,
}

fn fly_on(
    sc: &Scenario,
    opts: &HilOptions,
    site: NodeSite<'_>,
    log: impl FnMut(&str),
) -> Result<HilSummary, crate::Error> {
    scenario_hil(sc, opts, site, log).map(|r| r.summary)
}

/// The QEMU run, the in-process run of the same scenario and seed, and how they agree.
fn fly_qemu(
    sc: &Scenario,
    opts: &HilOptions,
    log: impl FnMut(&str),
) -> Result<(HilSummary, serde_json::Value), crate::Error> {
    let (bin, d) = match &sc.problem {
        Problem::Collision(c) => ("node_drag3d", c.disturbance_bound),
        Problem::WingRock(w) => ("node_wing_rock", w.disturbance_bound),
    };
    let elf = crate::link::qemu::build_image(bin, opts.noise_over_d * d)?;
    let mut q = crate::link::qemu::QemuLink::start(&elf, &[], std::time::Duration::from_secs(10))?;
    let qemu = fly_on(sc, opts, NodeSite::External(&mut q), log)?;
    let stack = q.stack_high_water()?;
    drop(q);
    let inproc = fly_on(sc, opts, NodeSite::InProcess, |_| {})?;
    let agreement = crate::hil::compare(&qemu, &inproc);
    let fp = crate::link::elf::footprint(&elf)?;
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

/// Flies the scenario and writes `summary.json`; the run's progress lines go to stdout.
pub fn run(args: &Args) -> Outcome<HilReport> {
    let opts = args.options()?;
    let sc = load_scenario(&args.scenario)?;
    let log = |line: &str| println!("  {line}");
    let result = if args.link == LinkArg::Qemu {
        fly_qemu(&sc, &opts, log)
    } else {
        fly_on(&sc, &opts, NodeSite::InProcess, log)
            .map(|s| (s, serde_json::json!({"link": "inproc"})))
    };
    let (summary, extra) = result.map_err(|e| format!("{}: {e}", args.scenario.display()))?;
    let mut value = serde_json::to_value(&summary).unwrap_or_default();
    if let (Some(obj), Some(more)) = (value.as_object_mut(), extra.as_object()) {
        for (k, v) in more {
            obj.insert(k.clone(), v.clone());
        }
    }
    let json = value.to_string();
    write_file(&args.out.join("summary.json"), &json)?;
    Ok(HilReport {
        name: sc.name,
        summary,
        json,
    })
}

impl Report for HilReport {
    /// No tube violation, no collision, no corrupted frame accepted, the truth always
    /// inside the node's box.
    fn passed(&self) -> bool {
        let s = &self.summary;
        s.violations == 0
            && s.collisions == 0
            && s.accepted_corrupt_frames == 0
            && s.truth_always_inside
    }
    fn print(&self) {
        let s = &self.summary;
        println!(
            "host-in-the-loop {}: {:.2} s simulated in {:.2} s ({:.2} s planning)",
            self.name, s.sim_seconds, s.wall_seconds, s.planning_seconds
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
            s.frames_sent, s.bus_frames, s.frames_rejected, s.accepted_corrupt_frames, s.retransmissions
        );
        println!("  link down {:?}", s.link_down);
        println!("  link up   {:?}", s.link_up);
        println!("  nacks {:?}, faults {:?}", s.nacks, s.faults);
        if let Some(b) = s.node_static_bytes {
            println!("  node static memory {b} bytes");
        }
    }
    fn json(&self) -> String {
        self.json.clone()
    }
}
