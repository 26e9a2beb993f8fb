//! # harness — the plant side of the DTMPC project
//!
//! Simulates the true plants, disturbances and sensor, closes the loop around
//! [`firmware_core`] (in `f32` or `f64`) and checks the tube on a fine grid; flies the node
//! host in the loop through frames; runs the thesis's experiments; and is the `harness`
//! command line. Six layers, each a folder, each importing only the layers below it:
//!
//! | layer | what |
//! |---|---|
//! | [`cli`] | the `harness` commands: one module each, a report per command, one exit-code policy |
//! | [`experiments`] | the thesis's experiments (Table 4.2, Fig. 4-2 traces, identification runs, sharded campaigns), `montecarlo`, `reproduce` (every figure and table, one registry), `mission_run` (`harness run`) |
//! | [`report`] | `csvlog` (CSV logs and tables), `plots` (top views and time series, SVG + PNG) |
//! | [`hil`] | the host-in-the-loop runner (plant ↔ node through frames only, re-planning on bounds), `missions` (ADTMPC collision and bandwidth missions, node configurations), `firmware_timing` (latency, period and SMID figures of a mission under QEMU) |
//! | [`sim`] | `plant` (true dynamics, RK4, the zero-order-hold stepper), `disturbance`, `sensor`, `closed_loop` (the closed-loop runner), `scenarios` (built-in and random scenarios) |
//! | [`link`] | node links (in process, the faulty link that wraps one, the fault injector), `qemu` (the image under QEMU), `elf` (flash, static RAM, panic symbols) |
//!
//! Beside the layers, used by all of them: [`error`], the harness's one error type
//! ([`Error`]; the command line turns it into a sentence and exit code 2).
#![deny(missing_docs)]

pub mod cli;
pub mod error;
pub mod experiments;
pub mod hil;
pub mod link;
pub mod report;
pub mod sim;

pub use error::Error;
