//! The planning problems.
//!
//! - [`collision`]: thesis Problem 6 — collision avoidance with the drag model.
//! - [`wing_rock`]: thesis Problems 7 and 10 — optimise `α(t)` for a given roll reference
//!   subject to `Ω(t) ≤ φ̃_max`.

pub mod collision;
pub mod wing_rock;
