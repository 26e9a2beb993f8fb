//! The two reference systems of SPEC §8.
//!
//! - [`drag3d::Drag3d`]: double integrator with quadratic drag and gravity (thesis 4.1),
//!   `r̈ = g − C_d ‖ṙ‖ ṙ + u + d`, `m = 3`, `p = 1` (all three axes share `C_d`).
//! - [`wing_rock::WingRock`]: wing-rock roll dynamics (thesis 4.5),
//!   `φ̈ = a1 φ + a2 φ̇ + a3 |φ| φ̇ + a4 |φ̇| φ̇ + u + d`, `m = 1`, `p = 4`.

pub mod drag3d;
pub mod wing_rock;

pub use drag3d::Drag3d;
pub use wing_rock::WingRock;
