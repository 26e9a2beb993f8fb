//! `harness measure-firmware`: instruction counts, stack, flash and static RAM of the
//! Cortex-M4F firmware under QEMU (`-icount shift=0`: instructions, not cycles), against
//! the firmware's targets.

use super::{Outcome, Report};

/// Arguments of `harness measure-firmware`.
#[derive(Clone, Debug, clap::Args)]
pub struct Args {
    /// Print the results as a JSON object on the last line.
    #[arg(long)]
    pub json: bool,
    /// Fail (exit 1) when a target is missed (by default only a failed measurement fails,
    /// with exit 2).
    #[arg(long)]
    pub check_targets: bool,
}

/// The measurements' verdict (the numbers were printed as they were measured).
pub struct MeasureReport {
    targets_met: bool,
    check_targets: bool,
    json: String,
}

/// Builds the images, runs them under QEMU and prints the measurements.
pub fn run(args: &Args) -> Outcome<MeasureReport> {
    let (targets_met, json) = measure(args.json)?;
    Ok(MeasureReport {
        targets_met,
        check_targets: args.check_targets,
        json: json.unwrap_or_default(),
    })
}

impl Report for MeasureReport {
    /// Every target met, or targets not checked.
    fn passed(&self) -> bool {
        self.targets_met || !self.check_targets
    }
    fn print(&self) {
        println!(
            "targets: {}",
            if self.targets_met {
                "all met"
            } else {
                "some MISSED (see above)"
            }
        );
    }
    fn json(&self) -> String {
        self.json.clone()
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

/// Runs the measurements, printing them as they come: whether every target is met, and the
/// JSON with `json`.
fn measure(json: bool) -> Result<(bool, Option<String>), crate::Error> {
    use crate::link::qemu::{build_image, run_measurement};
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
        let fp = crate::link::elf::footprint(&e)?;
        let session = crate::hil::firmware_timing::mission_session(bin, &root.join(scenario))?;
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
            |name: &str, s: &crate::hil::firmware_timing::Spread, limit: u64, ok: &mut bool| {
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
    let json = json.then(|| {
        let counts: serde_json::Map<String, serde_json::Value> = counts
            .iter()
            .map(|(k, v)| (k.clone(), serde_json::json!(v)))
            .collect();
        serde_json::json!({"unit": "instructions under QEMU -icount shift=0", "profile": "opt-level 2, lto fat, codegen-units 1", "counts": counts, "images": images, "targets_met": ok}).to_string()
    });
    Ok((ok, json))
}
