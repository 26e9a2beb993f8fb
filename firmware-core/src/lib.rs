//! # firmware-core — the embedded half of Dynamic Tube MPC
//!
//! `#![no_std]`, no `alloc`, every capacity a const generic, generic over the float
//! ([`Real`]: `f32` on a microcontroller, `f64` on a host), and panic-free on every input:
//! bad input returns an error or a status, never a panic and never a NaN command
//! (the crate denies `unwrap`, `expect`, `panic!` and slice indexing).
//!
//! Map of the crate (one module per mathematical object; SPEC = `shared/SPEC.md`):
//!
//! | module | object | SPEC / thesis |
//! |---|---|---|
//! | [`real`] | the scalar type, rounding constants, the `libm` functions a model must use | — |
//! | [`model`] | system class `ÿ = F0 + φᵀθ + B u + d`, parameter box Θ, uncertainty bounds | §1, (3.1) |
//! | [`models`] | `Drag3d` (thesis 4.1) and `WingRock` (thesis 4.5) | §8 |
//! | [`boundary_layer`] | the boundary-layer sliding controller | §2, (3.17), (3.18), (3.23) |
//! | [`tube`] | Φ, Ω propagation (sound exponential step, held-command excess) and the tube monitor | §3, (3.22), (3.25) |
//! | [`control_period`] | one control period: command, monitor, forcing, tube step (the node's and the closed loop's) | §2, §3 |
//! | [`lp`] | small dense LP over a box (bounded dual simplex, warm starts, certificates, no heap) | §6 |
//! | [`smid`] | bounded-window set-membership identification with dual certificates, work-bounded update jobs, the identification schedule | §6, Alg. 1 |
//! | [`plan_buffer`] | streamed plan segments, Hermite reference, sound step bounds | §3, §7 |
//! | [`node`] | the controller node: validate, switch, control, monitor, identify, report | §7, DESIGN "The node" |
//! | [`presets`] | node configurations of the thesis experiments (Tables 4.3/4.4, 6.1) | §8 |
//! | `workloads` | deterministic kernel workloads for benchmarks and on-target counts (feature `workloads`; not part of a node) | — |
//! | [`protocol`] | frames (postcard + CRC-32 + COBS) and messages | DESIGN "The wire", `docs/wire-format.md` |
//!
//! The corrected forms of SPEC §9 are implemented; where this crate deviates from the SPEC
//! text itself (input-gain gain `(I − Δ_B)⁻¹`, see [`boundary_layer`]) the reason is written
//! beside the code.
#![no_std]
#![deny(missing_docs)]
// The panic contract (Cargo.toml [lints]) binds the library, not its unit tests.
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::indexing_slicing,
        clippy::panic
    )
)]

pub mod boundary_layer;
pub mod control_period;
pub mod error;
pub mod lp;
pub mod model;
pub mod models;
pub mod node;
pub mod plan_buffer;
pub mod presets;
pub mod protocol;
pub mod real;
pub mod reference;
pub mod smid;
pub mod tube;
#[cfg(feature = "workloads")]
pub mod workloads;

pub use error::InputError;
pub use real::{LibmMath, Real};

/// The linear algebra this crate is written in (`no_std`, `libm`), re-exported so that a
/// model crate uses the same version and features without naming them
/// (`firmware_core::nalgebra::SVector`).
pub use nalgebra;

/// The fixed-capacity collections of the wire and the node, re-exported for the same reason.
pub use heapless;
