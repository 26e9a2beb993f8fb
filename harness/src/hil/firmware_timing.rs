//! The node images' worst-case work, measured where it happens: a whole ADTMPC mission flown
//! processor-in-the-loop with QEMU counting instructions (`-icount shift=0`), the node timing
//! every exchange with its own SysTick (`firmware/src/lib.rs`, the timing record). A session
//! has everything a period can hold: plan segments and model updates arriving, plan switches,
//! telemetry, SMID samples and update jobs, bounds reports.
//!
//! Figures are **instructions under QEMU** (one SysTick tick of the 25 MHz model clock is 40
//! instructions, so the resolution is 40), not cycles: on a Cortex-M4F an FPU divide or
//! square root takes 14 cycles and a flash wait state adds more, so a real part needs
//! headroom over these counts (README, "Measured").

use crate::hil::missions::{scenario_hil, HilOptions, NodeSite};
use crate::link::qemu::{build_image, QemuLink};
use crate::link::ExchangeTiming;
use crate::Error;
use serde::Serialize;
use std::path::Path;
use std::time::Duration;

/// Instructions per SysTick tick under `-icount shift=0` on the mps2-an386 (25 MHz).
pub const INSTRUCTIONS_PER_TICK: u64 = 40;

/// Median, 99th percentile and maximum of a sample (nearest rank).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    /// Number of values.
    pub count: usize,
    /// Median.
    pub median: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Maximum.
    pub max: u64,
}

impl Spread {
    /// The spread of `values` (all zero when empty).
    pub fn of(values: &[u64]) -> Self {
        let mut v = values.to_vec();
        v.sort_unstable();
        let rank = |q: f64| {
            if v.is_empty() {
                0
            } else {
                let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
                v[i]
            }
        };
        Self {
            count: v.len(),
            median: rank(0.5),
            p99: rank(0.99),
            max: v.last().copied().unwrap_or(0),
        }
    }
}

/// What one mission session showed (instructions).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SessionTiming {
    /// The scenario flown.
    pub scenario: String,
    /// Control periods (exchanges with a measurement).
    pub periods: usize,
    /// From the last byte of a Measurement frame to its Command frame encoded.
    pub command_latency: Spread,
    /// All work of a control period (its frames, its command, the rest of its period, its
    /// identification work).
    pub period: Spread,
    /// One SMID update, over all the periods it ran in (its identification work).
    pub smid_update: Spread,
    /// SMID updates completed.
    pub smid_updates: usize,
    /// Re-plans flown.
    pub replans: usize,
    /// The node's stack high-water mark after the session (bytes).
    pub stack_high_water: u32,
}

/// The figures of a session's timing records.
pub fn summarise(scenario: &str, timings: &[ExchangeTiming]) -> SessionTiming {
    let ins = |ticks: u32| u64::from(ticks) * INSTRUCTIONS_PER_TICK;
    let periods: Vec<&ExchangeTiming> = timings.iter().filter(|t| t.command_ticks > 0).collect();
    let mut updates = Vec::new();
    let (mut running, mut acc) = (false, 0u64);
    for t in timings {
        if running || t.update_running || t.update_completed {
            acc += ins(t.identify_ticks);
        }
        if t.update_completed {
            updates.push(acc);
            acc = 0;
        }
        running = t.update_running;
        if !running && !t.update_completed {
            acc = 0;
        }
    }
    SessionTiming {
        scenario: scenario.to_string(),
        periods: periods.len(),
        command_latency: Spread::of(
            &periods
                .iter()
                .map(|t| ins(t.command_ticks))
                .collect::<Vec<_>>(),
        ),
        period: Spread::of(
            &timings
                .iter()
                .map(|t| ins(t.work_ticks))
                .collect::<Vec<_>>(),
        ),
        smid_updates: updates.len(),
        smid_update: Spread::of(&updates),
        ..SessionTiming::default()
    }
}

/// Flies `scenario`'s mission with the node image `bin` under QEMU with instruction counting
/// (noise 0, seed 3, a clean link: the conditions of the processor-in-the-loop rows in README)
/// and returns the node's timing of it.
pub fn mission_session(bin: &str, scenario: &Path) -> Result<SessionTiming, Error> {
    let sc = host_planner::scenario::Scenario::load(scenario)?;
    let elf = build_image(bin, 0.0)?;
    let mut q = QemuLink::start(&elf, &["-icount", "shift=0"], Duration::from_secs(30))?;
    let opts = HilOptions {
        noise_over_d: 0.0,
        seed: 3,
        faults: crate::link::FaultConfig::default(),
        record_trace: false,
        clock: crate::hil::Clock::LockStep,
    };
    let run = scenario_hil(&sc, &opts, NodeSite::External(&mut q), |_| {})?;
    let stack = q.stack_high_water()?;
    let mut s = summarise(&sc.name, &run.summary.timings);
    s.replans = run.summary.replans;
    s.stack_high_water = stack;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(work: u32, command: u32, identify: u32, done: bool, running: bool) -> ExchangeTiming {
        ExchangeTiming {
            work_ticks: work,
            command_ticks: command,
            identify_ticks: identify,
            update_completed: done,
            update_running: running,
        }
    }

    #[test]
    fn an_update_is_summed_over_the_periods_it_ran_in() {
        let records = [
            t(10, 2, 1, false, false),
            t(30, 2, 20, false, true),
            t(30, 2, 25, false, true),
            t(20, 2, 5, true, false),
            t(10, 2, 1, false, false),
            t(12, 2, 3, true, false),
        ];
        let s = summarise("x", &records);
        assert_eq!(s.smid_updates, 2);
        assert_eq!(s.smid_update.max, 50 * INSTRUCTIONS_PER_TICK);
        assert_eq!(s.period.max, 30 * INSTRUCTIONS_PER_TICK);
        assert_eq!(s.command_latency.max, 2 * INSTRUCTIONS_PER_TICK);
        assert_eq!(Spread::of(&[5, 1, 3]).median, 3);
        assert_eq!(Spread::of(&[]).max, 0);
    }
}
