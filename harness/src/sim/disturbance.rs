//! Disturbance generators `d(t)` with `|d_i| ≤ D_i` by construction (every value is clamped
//! to the bound), deterministic from a seed. Random kinds are pre-generated on a hold grid
//! at construction, so a value never depends on how often or in which order it is queried.

use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// The kind of disturbance (each output gets its own realisation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DisturbanceKind {
    /// `d = 0`.
    Zero,
    /// `d_i = c_i D_i` with a fixed `c_i ∈ [−1, 1]` drawn from the seed.
    Constant,
    /// `d_i = D_i sin(2π f t + ϕ_i)`: reaches `±D` (exciting, as in thesis Figs. 6-1, 6-9).
    Sinusoid {
        /// Frequency `f` (Hz).
        frequency_hz: f64,
    },
    /// Uniform in `[−D, D]`, held for `hold_s`.
    UniformRandom {
        /// Hold time (s).
        hold_s: f64,
    },
    /// Gaussian with standard deviation `sigma · D`, clipped to `±D`, held for `hold_s`.
    WhiteNoise {
        /// Hold time (s): the noise bandwidth is about `1 / (2 hold_s)`.
        hold_s: f64,
        /// Standard deviation as a fraction of `D`.
        sigma: f64,
    },
    /// `±D`, switching sign at random times (exponential gaps with mean `mean_switch_s`).
    BangBang {
        /// Mean time between switches (s).
        mean_switch_s: f64,
    },
    /// The adversary `d = D · sign(s)`: always pushes the sliding variable outward.
    SignOfS,
}

impl DisturbanceKind {
    /// `true` for the kinds that act against the controller.
    pub fn is_adversarial(&self) -> bool {
        matches!(
            self,
            DisturbanceKind::BangBang { .. } | DisturbanceKind::SignOfS
        )
    }
}

/// The names of the kinds on the command line, each with its default parameters
/// ([`DisturbanceKind::named`]).
pub const DISTURBANCE_NAMES: [&str; 7] = [
    "zero",
    "constant",
    "sinusoid",
    "uniform",
    "white-noise",
    "bang-bang",
    "sign-of-s",
];

impl DisturbanceKind {
    /// The kind from its JSON form (`{"kind": "sinusoid", "frequency_hz": 0.5}`), its
    /// parameters checked ([`DisturbanceKind::check`]). Every key must be the kind's own:
    /// serde ignores extra keys of a unit kind (`{"kind": "zero", "x": 1}`) even with
    /// `deny_unknown_fields`, so they are compared here.
    pub fn from_json(text: &str) -> Result<Self, crate::Error> {
        let bad = |e: String| crate::Error::Invalid(format!("disturbance: {e}"));
        let given: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        let kind: Self = serde_json::from_value(given.clone()).map_err(|e| bad(e.to_string()))?;
        let own = serde_json::to_value(kind).map_err(|e| bad(e.to_string()))?;
        if let (Some(given), Some(own)) = (given.as_object(), own.as_object()) {
            if let Some(extra) = given.keys().find(|k| !own.contains_key(*k)) {
                return Err(bad(format!("unknown field `{extra}` for this kind")));
            }
        }
        kind.check()?;
        Ok(kind)
    }

    /// Checks the parameters: a frequency finite and `≥ 0`, hold and switch times finite
    /// and `> 0`, `σ` finite and `> 0`; the error names the field.
    pub fn check(&self) -> Result<(), crate::Error> {
        let (name, v, positive) = match *self {
            Self::Sinusoid { frequency_hz } => ("frequency_hz", frequency_hz, false),
            Self::UniformRandom { hold_s } => ("hold_s", hold_s, true),
            Self::WhiteNoise { hold_s, sigma } => {
                if !(sigma.is_finite() && sigma > 0.0) {
                    return Err(crate::Error::Invalid(format!(
                        "disturbance sigma must be a finite number > 0, not {sigma}"
                    )));
                }
                ("hold_s", hold_s, true)
            }
            Self::BangBang { mean_switch_s } => ("mean_switch_s", mean_switch_s, true),
            Self::Zero | Self::Constant | Self::SignOfS => return Ok(()),
        };
        if v.is_finite() && (v > 0.0 || (!positive && v == 0.0)) {
            Ok(())
        } else {
            Err(crate::Error::Invalid(format!(
                "disturbance {name} must be a finite number {} 0, not {v}",
                if positive { ">" } else { ">=" }
            )))
        }
    }

    /// The kind called `name` ([`DISTURBANCE_NAMES`], or its JSON `kind`, e.g.
    /// `uniform_random`) with its default parameters: a 0.5 Hz sinusoid (thesis Figs. 6-1,
    /// 6-9), uniform values held 0.05 s, white noise held 0.05 s with `σ = 0.5 D`, bang-bang
    /// switching every 0.5 s on average.
    pub fn named(name: &str) -> Result<Self, crate::Error> {
        Ok(match name {
            "zero" => Self::Zero,
            "constant" => Self::Constant,
            "sinusoid" => Self::Sinusoid { frequency_hz: 0.5 },
            "uniform" | "uniform_random" => Self::UniformRandom { hold_s: 0.05 },
            "white-noise" | "white_noise" => Self::WhiteNoise {
                hold_s: 0.05,
                sigma: 0.5,
            },
            "bang-bang" | "bang_bang" => Self::BangBang { mean_switch_s: 0.5 },
            "sign-of-s" | "sign_of_s" => Self::SignOfS,
            other => {
                return Err(crate::Error::Invalid(format!(
                    "no disturbance {other:?}: the kinds are {}",
                    DISTURBANCE_NAMES.join(", ")
                )))
            }
        })
    }
}

/// A realised disturbance over `[0, horizon]`.
#[derive(Clone, Debug)]
pub struct Disturbance<const M: usize> {
    kind: DisturbanceKind,
    bound: SVector<f64, M>,
    /// Per output: constants, phases, or the held values on the hold grid.
    levels: Vec<SVector<f64, M>>,
    /// Bang-bang switching times per output (sorted).
    switches: Vec<Vec<f64>>,
    hold: f64,
}

impl<const M: usize> Disturbance<M> {
    /// Realises `kind` with bound `D` over `[0, horizon]` from `seed`.
    pub fn new(kind: DisturbanceKind, bound: SVector<f64, M>, horizon: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut levels = Vec::new();
        let mut switches = vec![Vec::new(); M];
        let mut hold = 1.0;
        match kind {
            DisturbanceKind::Zero | DisturbanceKind::SignOfS => {}
            DisturbanceKind::Constant => {
                levels.push(SVector::from_fn(|_, _| rng.random_range(-1.0..=1.0)))
            }
            DisturbanceKind::Sinusoid { .. } => levels.push(SVector::from_fn(|_, _| {
                rng.random_range(0.0..std::f64::consts::TAU)
            })),
            DisturbanceKind::UniformRandom { hold_s } => {
                hold = hold_s.max(1e-6);
                let n = (horizon / hold).ceil() as usize + 2;
                levels = (0..n)
                    .map(|_| SVector::from_fn(|_, _| rng.random_range(-1.0..=1.0)))
                    .collect();
            }
            DisturbanceKind::WhiteNoise { hold_s, sigma } => {
                hold = hold_s.max(1e-6);
                let n = (horizon / hold).ceil() as usize + 2;
                levels = (0..n)
                    .map(|_| {
                        SVector::from_fn(|_, _| {
                            let g: f64 = StandardNormal.sample(&mut rng);
                            (g * sigma).clamp(-1.0, 1.0)
                        })
                    })
                    .collect();
            }
            DisturbanceKind::BangBang { mean_switch_s } => {
                for out in switches.iter_mut() {
                    let mut t = 0.0;
                    while t < horizon {
                        let gap: f64 = -mean_switch_s.max(1e-6) * (1.0 - rng.random::<f64>()).ln();
                        t += gap;
                        out.push(t);
                    }
                }
                levels.push(SVector::from_fn(|_, _| {
                    if rng.random::<bool>() {
                        1.0
                    } else {
                        -1.0
                    }
                }));
            }
        }
        Self {
            kind,
            bound,
            levels,
            switches,
            hold,
        }
    }

    /// The kind.
    pub fn kind(&self) -> DisturbanceKind {
        self.kind
    }

    /// `d(t)`; `s` is the sliding variable at that instant (used by [`DisturbanceKind::SignOfS`]).
    pub fn value(&self, t: f64, s: &SVector<f64, M>) -> SVector<f64, M> {
        let unit: SVector<f64, M> = match self.kind {
            DisturbanceKind::Zero => SVector::zeros(),
            DisturbanceKind::Constant => {
                self.levels.first().copied().unwrap_or_else(SVector::zeros)
            }
            DisturbanceKind::Sinusoid { frequency_hz } => {
                let phases = self.levels.first().copied().unwrap_or_else(SVector::zeros);
                phases.map(|p| (std::f64::consts::TAU * frequency_hz * t + p).sin())
            }
            DisturbanceKind::UniformRandom { .. } | DisturbanceKind::WhiteNoise { .. } => {
                let k = (t.max(0.0) / self.hold) as usize;
                self.levels
                    .get(k.min(self.levels.len().saturating_sub(1)))
                    .copied()
                    .unwrap_or_else(SVector::zeros)
            }
            DisturbanceKind::BangBang { .. } => {
                let start = self.levels.first().copied().unwrap_or_else(SVector::zeros);
                SVector::from_fn(|i, _| {
                    let flips = self
                        .switches
                        .get(i)
                        .map_or(0, |sw| sw.partition_point(|&ts| ts <= t));
                    if flips % 2 == 0 {
                        start[i]
                    } else {
                        -start[i]
                    }
                })
            }
            DisturbanceKind::SignOfS => s.map(|v| {
                if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }),
        };
        unit.map(|v| v.clamp(-1.0, 1.0)).component_mul(&self.bound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_respects_its_bound() {
        let d = SVector::<f64, 3>::new(0.5, 1.0, 0.25);
        let kinds = [
            DisturbanceKind::Zero,
            DisturbanceKind::Constant,
            DisturbanceKind::Sinusoid { frequency_hz: 0.3 },
            DisturbanceKind::UniformRandom { hold_s: 0.05 },
            DisturbanceKind::WhiteNoise {
                hold_s: 0.01,
                sigma: 2.0,
            },
            DisturbanceKind::BangBang { mean_switch_s: 0.2 },
            DisturbanceKind::SignOfS,
        ];
        for (seed, kind) in kinds.into_iter().enumerate() {
            let dist = Disturbance::new(kind, d, 5.0, seed as u64);
            for k in 0..5000 {
                let t = k as f64 * 1e-3;
                let v = dist.value(t, &SVector::<f64, 3>::new(1.0, -2.0, 0.0));
                assert!(
                    v.iter().zip(d.iter()).all(|(x, b)| x.abs() <= *b),
                    "{kind:?} at {t}"
                );
            }
        }
    }

    #[test]
    fn bang_bang_switches_and_sign_of_s_opposes() {
        let d = SVector::<f64, 1>::new(1.0);
        let bb = Disturbance::new(DisturbanceKind::BangBang { mean_switch_s: 0.1 }, d, 2.0, 7);
        let values: Vec<f64> = (0..2000).map(|k| bb.value(k as f64 * 1e-3, &d).x).collect();
        assert!(values.iter().all(|v| v.abs() == 1.0));
        assert!(values.windows(2).filter(|w| w[0] != w[1]).count() > 5);
        let adv = Disturbance::new(DisturbanceKind::SignOfS, d, 1.0, 0);
        assert_eq!(adv.value(0.0, &SVector::<f64, 1>::new(-0.3)).x, -1.0);
    }
}
