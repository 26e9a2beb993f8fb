//! `harness` — the command-line front door of the DTMPC project: parses the command line
//! and dispatches to [`harness::cli`], where each command lives in a module of its own
//! with its report. Exit codes, for every command: 0 pass, 1 a guarantee or target failed,
//! 2 bad input or usage (see [`harness::cli`]).

use clap::{Parser, Subcommand};
use harness::cli::{
    conclude, demo, fly, hil, measure_firmware, merge, montecarlo, plan, reproduce, run, smid_sweep,
};
use std::process::ExitCode;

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

#[derive(Subcommand)]
enum Command {
    /// Built-in default scenario: wing rock flying a roll manoeuvre with SMID running.
    Demo(demo::Args),
    /// Monte Carlo tube-invariance campaign over random scenarios.
    Montecarlo(montecarlo::Args),
    /// Combines shard files of one scenario Monte Carlo campaign.
    Merge(merge::Args),
    /// Plan a scenario file (DTMPC/ADTMPC by SCP on Clarabel) and certify its tube.
    Plan(plan::Args),
    /// Plan a scenario file and fly its certified plan once, closed loop, with the firmware
    /// core in f32 or f64 (disturbance, noise, seed); writes the full-precision trace.
    Fly(fly::Args),
    /// Plan, fly host-in-the-loop, plot and summarise one scenario file (ADTMPC scenarios
    /// re-plan with the node's identified boxes; others fly their certified plan).
    Run(run::Args),
    /// Host-in-the-loop ADTMPC: plant and planner talk to the controller node through frames
    /// only; the node's SMID bounds trigger re-plans (collision: minimum time; wing rock:
    /// bandwidth).
    Hil(hil::Args),
    /// Regenerates a thesis figure or table into an output folder: figures as SVG + PNG,
    /// the plotted data as CSV, the numbers as JSON (thesis values beside ours).
    Reproduce(reproduce::Args),
    /// Instruction counts, stack, flash and static RAM of the Cortex-M4F firmware under
    /// QEMU (`-icount shift=0`: instructions, not cycles).
    MeasureFirmware(measure_firmware::Args),
    /// C_d identification versus sensor noise (thesis Table 6.2): N = 0, D/2, D, 2D, 5D.
    SmidSweep(smid_sweep::Args),
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Demo(a) => conclude(demo::run(&a), a.json),
        Command::Montecarlo(a) => conclude(montecarlo::run(&a), a.json),
        Command::Merge(a) => conclude(merge::run(&a), a.json),
        Command::Plan(a) => conclude(plan::run(&a), a.json),
        Command::Fly(a) => conclude(fly::run(&a), a.json),
        Command::Run(a) => conclude(run::run(&a), a.json),
        Command::Hil(a) => conclude(hil::run(&a), a.json),
        Command::Reproduce(a) => conclude(reproduce::run(&a), a.json),
        Command::MeasureFirmware(a) => conclude(measure_firmware::run(&a), a.json),
        Command::SmidSweep(a) => conclude(smid_sweep::run(&a), a.json),
    }
}
