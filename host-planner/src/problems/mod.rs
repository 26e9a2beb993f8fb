//! The planning problems.
//!
//! - [`wing_rock`]: thesis Problems 7 and 10 — optimise `α(t)` for a given roll reference
//!   subject to `Ω(t) ≤ φ̃_max`.

pub mod wing_rock;
