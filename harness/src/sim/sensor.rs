//! The acceleration sensor: `a = ÿ + n`, `|n_i| ≤ N_i`, seeded and deterministic.

use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the sensor noise is drawn inside its bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoiseMode {
    /// Uniform in `[−N, N]`.
    Uniform,
    /// Exactly `±N` with a random sign: the worst case for SMID soundness.
    AtBound,
}

/// An accelerometer (or filtered derivative) with bounded noise.
#[derive(Clone, Debug)]
pub struct AccelSensor<const M: usize> {
    bound: SVector<f64, M>,
    mode: NoiseMode,
    rng: ChaCha8Rng,
}

impl<const M: usize> AccelSensor<M> {
    /// A sensor with noise bound `N ≥ 0` per output.
    pub fn new(bound: SVector<f64, M>, mode: NoiseMode, seed: u64) -> Self {
        Self {
            bound: bound.map(f64::abs),
            mode,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
    /// The noise bound `N`.
    pub fn bound(&self) -> &SVector<f64, M> {
        &self.bound
    }
    /// One reading of the true acceleration.
    pub fn measure(&mut self, accel: &SVector<f64, M>) -> SVector<f64, M> {
        let mode = self.mode;
        let noise = self.bound.map(|n| {
            if n == 0.0 {
                return 0.0;
            }
            match mode {
                NoiseMode::Uniform => self.rng.random_range(-n..=n),
                NoiseMode::AtBound => {
                    if self.rng.random::<bool>() {
                        n
                    } else {
                        -n
                    }
                }
            }
        });
        accel + noise
    }
}
