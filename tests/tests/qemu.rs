//! The QEMU link's failure modes (needs `qemu-system-arm`, the thumbv7em target and
//! flip-link, so these are `#[ignore]`d in `cargo test --workspace`; CI runs them with
//! `cargo test -p dtmpc-tests --test qemu -- --ignored`).

use harness::link::NodeLink;
use harness::qemu::{build_image, QemuLink};
use std::time::{Duration, Instant};

#[test]
#[ignore = "needs qemu-system-arm and the firmware toolchain"]
fn a_qemu_that_cannot_start_is_a_clear_error() {
    let missing = std::path::Path::new("/nonexistent/image.elf");
    let Err(err) = QemuLink::start(missing, &[], Duration::from_secs(10)) else {
        panic!("no image, no link")
    };
    assert!(err.contains("no firmware image"), "{err}");
    // An image QEMU cannot boot (not an ELF): QEMU exits before connecting.
    let junk = std::env::temp_dir().join("dtmpc-not-an-image.elf");
    std::fs::write(&junk, b"not an image").unwrap();
    let Err(err) = QemuLink::start(&junk, &[], Duration::from_secs(10)) else {
        panic!("QEMU cannot boot it")
    };
    assert!(err.contains("exited") || err.contains("connect"), "{err}");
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
    assert!(err.contains("did not answer"), "{err}");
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
        err.contains("died") || err.contains("cannot write") || err.contains("did not answer"),
        "{err}"
    );
}
