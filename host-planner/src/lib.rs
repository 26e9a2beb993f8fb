//! # host-planner — the DTMPC/ADTMPC planner (host side)
//!
//! Placeholder crate: the SCP planner on Clarabel arrives with the planner issue. It will
//! turn a scenario into a `Plan` (nominal trajectory, feedforward, `α(t)` and a certified
//! tube `Φ(t)`, `Ω(t)`) using the model and tube semantics of [`firmware_core`].
#![deny(missing_docs)]

pub use firmware_core;
