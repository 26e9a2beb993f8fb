//! The simulated world: the true plants and their stepper, disturbances, the sensor, the
//! closed-loop runner around firmware-core, and the built-in scenarios. Imports nothing of
//! the other layers.

pub mod closed_loop;
pub mod disturbance;
pub mod plant;
pub mod scenarios;
pub mod sensor;
