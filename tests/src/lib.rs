//! Shared helpers for the workspace-level tests: a proptest strategy over every random
//! choice of a closed-loop scenario ([`harness::sim::scenarios::Draw`]), so failures shrink.

use harness::sim::scenarios::Draw;
use proptest::prelude::*;

/// Any scenario draw: true θ anywhere in Θ, any of the seven disturbance kinds, any
/// reference, bandwidth profile, initial tube and initial error inside it, noise level and
/// mode, and in a quarter of cases an uncertain input gain.
pub fn any_draw() -> impl Strategy<Value = Draw> {
    let unit = || 0.0..=1.0f64;
    let signed = || -1.0..=1.0f64;
    let component = (
        prop::array::uniform3(unit()),
        unit(),
        prop::array::uniform3(0.0..6.3f64),
    );
    (
        prop::array::uniform4(unit()),
        any::<bool>(),
        prop::option::weighted(0.25, (unit(), signed())),
        (0usize..7, unit()),
        prop::collection::vec(component, 1..=3),
        prop::array::uniform3((unit(), unit(), unit(), 0.0..6.3f64)),
        prop::array::uniform3((unit(), unit())),
        prop::array::uniform3((signed(), signed())),
        (0usize..4, any::<bool>()),
        any::<(u64, u64)>(),
    )
        .prop_map(
            |(
                theta,
                wide_box,
                input_gain,
                disturbance,
                reference,
                alpha,
                tube0,
                initial,
                noise,
                seeds,
            )| Draw {
                theta,
                wide_box,
                input_gain,
                disturbance,
                reference,
                alpha,
                tube0,
                initial,
                noise,
                seeds,
            },
        )
}

/// Proptest settings for this suite: a fixed seed (reproducible in CI) and no failure files.
pub fn fixed_config(cases: u32, seed: u64) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}
pub mod legacy;
