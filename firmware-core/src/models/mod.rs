//! The two reference systems of SPEC §8.
//!
//! - [`drag::Drag`]: double integrator with quadratic drag and gravity (thesis 4.1),
//!   `r̈ = g − C_d ‖ṙ‖ ṙ + u + d`, `p = 1` (every axis shares `C_d`), in `m` position
//!   outputs: [`Drag3d`] (`m = 3`, the thesis's) and [`Drag2d`] (`m = 2`, a planar vehicle).
//! - [`wing_rock::WingRock`]: wing-rock roll dynamics (thesis 4.5),
//!   `φ̈ = a1 φ + a2 φ̇ + a3 |φ| φ̇ + a4 |φ̇| φ̇ + u + d`, `m = 1`, `p = 4`.

pub mod drag;
pub mod wing_rock;

pub use drag::{Drag, Drag2d, Drag3d};
pub use wing_rock::WingRock;
