//! ADTMPC for the pendulum, host in the loop: `cargo run --release -p dtmpc-example-pendulum
//! --example adtmpc [-- --qemu]` (with `--qemu`, the node is the Cortex-M4F image of
//! `firmware/` under QEMU; needs qemu-system-arm, the thumbv7em target and flip-link).
//! Prints the mission log and a summary line; exits 1 if a guarantee failed.

use harness::hil::missions::{HilOptions, NodeSite};
use harness::hil::Clock;
use pendulum::host::{fly, mission};

fn main() -> Result<(), harness::Error> {
    let opts = HilOptions {
        noise_over_d: 0.1,
        seed: 5,
        faults: Default::default(),
        record_trace: false,
        clock: Clock::LockStep,
    };
    let mut m = mission();
    let log = |l: &str| println!("{l}");
    let s = if std::env::args().any(|a| a == "--qemu") {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("firmware");
        let noise = opts.noise_over_d * pendulum::DISTURBANCE_BOUND;
        let elf = harness::link::qemu::build_image_in(&dir, "node_pendulum", noise)?;
        let mut q =
            harness::link::qemu::QemuLink::start(&elf, &[], std::time::Duration::from_secs(10))?;
        fly(&mut m, NodeSite::External(&mut q), &opts, log)?
    } else {
        fly(&mut m, NodeSite::InProcess, &opts, log)?
    };
    println!(
        "{} re-plans flown; tube exits {}; truth always inside the box: {}; box width reduction {:.1} % (a1), {:.1} % (a2)",
        s.replans, s.violations, s.truth_always_inside, s.reduction_percent[0], s.reduction_percent[1]
    );
    if s.violations > 0 || !s.truth_always_inside {
        std::process::exit(1);
    }
    Ok(())
}
