//! The QEMU link's failure modes (needs `qemu-system-arm`, the thumbv7em target and
//! flip-link, so these are `#[ignore]`d in `cargo test --workspace`; CI runs them with
//! `cargo test -p dtmpc-tests --test qemu -- --ignored`).

use harness::link::qemu::{build_image, QemuLink};
use harness::link::NodeLink;
use std::time::{Duration, Instant};

#[test]
#[ignore = "needs qemu-system-arm and the firmware toolchain"]
fn a_qemu_that_cannot_start_is_a_clear_error() {
    let missing = std::path::Path::new("/nonexistent/image.elf");
    let Err(err) = QemuLink::start(missing, &[], Duration::from_secs(10)) else {
        panic!("no image, no link")
    };
    assert!(
        matches!(&err, harness::Error::Firmware(why) if why.contains("no firmware image")),
        "{err}"
    );
    // An image QEMU cannot boot (not an ELF): QEMU exits before connecting.
    let junk = std::env::temp_dir().join("dtmpc-not-an-image.elf");
    std::fs::write(&junk, b"not an image").unwrap();
    let Err(err) = QemuLink::start(&junk, &[], Duration::from_secs(10)) else {
        panic!("QEMU cannot boot it")
    };
    assert!(
        matches!(&err, harness::Error::Firmware(why) if why.contains("exited") || why.contains("connect")),
        "{err}"
    );
}

#[test]
#[ignore = "needs qemu-system-arm and the firmware toolchain"]
fn a_node_that_stops_answering_times_out_instead_of_hanging() {
    let elf = build_image("node_wing_rock", 0.0).unwrap();
    let mut q = QemuLink::start(&elf, &[], Duration::from_secs(2)).unwrap();
    // A well-formed (empty) exchange first: the node answers.
    assert!(q.exchange(&[], &[]).is_ok());
    // Announce 100 host bytes but send none: the node waits for them, the harness must not.
    let start = Instant::now();
    let err = q
        .exchange_raw(&[100, 0])
        .expect_err("the node cannot answer");
    assert!(
        matches!(&err, harness::Error::Link(why) if why.contains("did not answer")),
        "{err}"
    );
    assert!(start.elapsed() < Duration::from_secs(10));
}

#[test]
#[ignore = "needs qemu-system-arm and the firmware toolchain"]
fn a_qemu_that_dies_is_reported() {
    let elf = build_image("node_wing_rock", 0.0).unwrap();
    let mut q = QemuLink::start(&elf, &[], Duration::from_secs(2)).unwrap();
    q.kill();
    let err = q.exchange(&[], &[]).expect_err("dead QEMU");
    assert!(
        matches!(&err, harness::Error::Link(why)
            if why.contains("died") || why.contains("cannot write") || why.contains("did not answer")),
        "{err}"
    );
}

/// Processor in the loop: the wing-rock ADTMPC run with the node as Cortex-M4F firmware
/// under QEMU and the same run in process agree bit for bit, command and state, every
/// period, with the same plans (firmware-core's transcendental functions come from `libm`
/// on both; with the host C library's `expf` the runs drifted apart by ~1e-5).
#[test]
#[ignore = "needs qemu-system-arm and the firmware toolchain"]
fn wing_rock_under_qemu_is_bit_identical_to_the_in_process_node() {
    use harness::hil::missions::{scenario_hil, HilOptions, NodeSite};
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/wing-rock-dtmpc.toml");
    let sc = host_planner::scenario::Scenario::load(&path).unwrap();
    let opts = HilOptions {
        noise_over_d: 0.0,
        seed: 1,
        faults: Default::default(),
        record_trace: true,
        clock: harness::hil::Clock::LockStep,
    };
    let elf = build_image("node_wing_rock", 0.0).unwrap();
    let mut q = QemuLink::start(&elf, &[], Duration::from_secs(10)).unwrap();
    let qemu = scenario_hil(&sc, &opts, NodeSite::External(&mut q), |_| {}).unwrap();
    drop(q);
    let inproc = scenario_hil(&sc, &opts, NodeSite::InProcess, |_| {}).unwrap();
    let a = harness::hil::compare(&qemu.summary, &inproc.summary);
    assert!(a.periods >= 11_000, "{a:?}");
    assert!(a.bit_identical && a.same_plans, "{a:?}");
    assert_eq!(a.max_command_difference, 0.0);
    assert_eq!(qemu.summary.violations, 0);
}
