//! # harness — the plant side of the DTMPC project
//!
//! Simulates the true plants, disturbances and sensor, closes the loop around
//! [`firmware_core`] (in `f32` or `f64`) and checks the tube on a fine grid.
//!
//! | module | what |
//! |---|---|
//! | [`plant`] | true dynamics (drag, wing rock) and RK4 |
//! | [`disturbance`] | zero, constant, sinusoid, uniform, white noise, bang-bang, `D·sign(s)` |
//! | [`sensor`] | acceleration sensor with bounded noise |
//! | [`reference`](mod@reference) | reference trajectories with jerk bounds, bandwidth profiles |
//! | [`closed_loop`] | the runner: ZOH control, plant sub-steps, fine-grid tube check, SMID |
//! | [`scenarios`] | built-in scenarios (the demo, SPEC §8 parameters) and random ones |
//! | [`montecarlo`] | Monte Carlo campaigns over random scenarios |
//! | [`csvlog`] | CSV logging of runs |
//! | [`link`] | node links (in-process) and the frame-level fault injector |
//! | [`hil`] | host-in-the-loop ADTMPC: plant ↔ node through frames only, re-planning on bounds |
//! | [`qemu`] | the node as Cortex-M4F firmware under QEMU: build, start, lock-step link, timeouts |
//! | [`elf`] | flash, static RAM and panic symbols of a firmware ELF |
//! | [`firmware_timing`] | the node images' command latency, worst period and SMID updates over a mission under QEMU |
//! | [`experiments`] | the thesis's experiments: Table 4.2, Fig. 4-2 traces, the identification runs of Table 6.2, sharded scenario campaigns |
//! | [`plots`] | figures (SVG + PNG): top views of planar plans with their tubes, time-series charts |
//! | [`missions`] | the ADTMPC collision and wing-rock missions, the fixed-plan mission, node configurations |
//! | [`mission_run`] | `harness run`: plan, fly host in the loop, plot, summarise |
//! | [`reproduce`] | every reproduced thesis figure and table, in one registry |
//! | [`cli`] | the `harness` commands: one module each, a report per command, one exit-code policy |
#![deny(missing_docs)]

pub mod cli;
pub mod closed_loop;
pub mod csvlog;
pub mod disturbance;
pub mod elf;
pub mod experiments;
pub mod firmware_timing;
pub mod hil;
pub mod link;
pub mod mission_run;
pub mod missions;
pub mod montecarlo;
pub mod plant;
pub mod plots;
pub mod qemu;
pub mod reproduce;
pub use host_planner::trajectory as reference;
pub mod scenarios;
pub mod sensor;
