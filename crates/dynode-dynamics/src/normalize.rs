//! Normalisation statistics fitted on the training data and stored with the model.
//!
//! Models work in normalised units: `s̃ = (s - μ_s) / σ_s`, `ã = (a - μ_a) / σ_a`, and their
//! outputs are scaled by the statistics of the state change, so a network sees inputs and
//! targets of order one whatever the env's units. With normalisation off every mean is 0 and
//! every std 1.

use dynode_autodiff::Scalar;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::dataset::Dataset;
use crate::error::{DynamicsError, Result};

/// Per-dimension means and standard deviations of observations, actions and one-step state
/// changes `s_{t+1} - s_t`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Mean of observations.
    pub obs_mean: Vec<f64>,
    /// Std of observations.
    pub obs_std: Vec<f64>,
    /// Mean of actions.
    pub act_mean: Vec<f64>,
    /// Std of actions.
    pub act_std: Vec<f64>,
    /// Mean of one-step state changes.
    pub delta_mean: Vec<f64>,
    /// Std of one-step state changes.
    pub delta_std: Vec<f64>,
}

/// A std below this is treated as 1: the dimension is (numerically) constant in the data. So
/// no fitted std is smaller, and a stored one that is is refused ([`Normalizer::validate`]).
pub const MIN_STD: f64 = 1e-8;

/// The largest magnitude of a mean or std: `sqrt(f64::MAX)`. Beyond it the fit's sums of
/// squares overflow, so [`Normalizer::fit`] refuses such data and no fitted statistic exceeds
/// it; a stored one that does is refused ([`Normalizer::validate`]).
pub const MAX_STAT: f64 = 1.340_780_792_994_259_6e154;

/// What makes stored normalisation statistics impossible for a model (a hand-edited or
/// damaged checkpoint or export): every variant names the field.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum NormalizerError {
    /// A vector of the wrong length.
    #[error("normalizer.{field} has {len} values, but the model's {dim} is {want}")]
    Length {
        /// `obs_mean`, `act_std`, ...
        field: &'static str,
        /// Its length.
        len: usize,
        /// `obs_dim` or `act_dim`.
        dim: &'static str,
        /// The length it must have.
        want: usize,
    },
    /// A mean that is not finite, or larger than any fit gives.
    #[error(
        "normalizer.{field}[{index}] is {value:?}: a mean must be finite and at most {max:?} in \
         magnitude",
        max = MAX_STAT
    )]
    Mean {
        /// `obs_mean`, `act_mean` or `delta_mean`.
        field: &'static str,
        /// The element.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A std that is not finite, or outside what a fit gives (0 and negative included).
    #[error(
        "normalizer.{field}[{index}] is {value:?}: a std must be finite, at least {min:?} and at \
         most {max:?}",
        min = MIN_STD,
        max = MAX_STAT
    )]
    Std {
        /// `obs_std`, `act_std` or `delta_std`.
        field: &'static str,
        /// The element.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Statistics whose step output map (`delta_mean / obs_std`, `delta_std / obs_std`, per
    /// second for DyNODE) is not a finite, non-zero number in the network's float type.
    #[error(
        "normalizer: {what}[{index}] / obs_std[{index}]{per} is {value:?}, which the network's \
         {bits}-bit floats cannot hold",
        per = if *per_second { " / dt" } else { "" }
    )]
    OutMap {
        /// `delta_mean` or `delta_std`.
        what: &'static str,
        /// The element.
        index: usize,
        /// The ratio, in `f64`.
        value: f64,
        /// Whether it is divided by the model's `dt` (DyNODE's field is per second).
        per_second: bool,
        /// The network's float width (32 or 64).
        bits: usize,
    },
}

fn mean_std(rows: impl Iterator<Item = impl AsRef<[f64]>>, dim: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut n, mut sum, mut sq) = (0usize, vec![0.0; dim], vec![0.0; dim]);
    for row in rows {
        for (j, &x) in row.as_ref().iter().enumerate() {
            sum[j] += x;
            sq[j] += x * x;
        }
        n += 1;
    }
    let n = n.max(1) as f64;
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sq
        .iter()
        .zip(&mean)
        .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
        .collect();
    (mean, std)
}

/// The stds in use from a group's raw stds: a (numerically) constant dimension gets 1; with a
/// `relative_floor` `f`, every other std is at least `f` times the group's largest, so that a
/// dimension that barely moved in the training data (cos θ of a pendulum hanging still) cannot
/// blow held-out inputs up to hundreds of its stds.
fn stds_in_use(raw: Vec<f64>, relative_floor: Option<f64>) -> Vec<f64> {
    let largest = raw.iter().copied().fold(0.0, f64::max);
    raw.into_iter()
        .map(|s| match relative_floor {
            _ if s < MIN_STD => 1.0,
            Some(f) => s.max(f * largest),
            None => s,
        })
        .collect()
}

impl Normalizer {
    /// Means 0, stds 1: no normalisation.
    pub fn identity(obs_dim: usize, act_dim: usize) -> Self {
        Normalizer {
            obs_mean: vec![0.0; obs_dim],
            obs_std: vec![1.0; obs_dim],
            act_mean: vec![0.0; act_dim],
            act_std: vec![1.0; act_dim],
            delta_mean: vec![0.0; obs_dim],
            delta_std: vec![1.0; obs_dim],
        }
    }

    /// Statistics of `data` (every observation, action and transition of every rollout).
    pub fn fit(data: &Dataset) -> Result<Self> {
        Self::fit_with_floor(data, None)
    }

    /// [`fit`](Self::fit), with every std at least `relative_floor` times the largest std of
    /// its group (observations, actions, state changes); `None` is [`fit`](Self::fit).
    pub fn fit_with_floor(data: &Dataset, relative_floor: Option<f64>) -> Result<Self> {
        // The rule of `ModelConfig::std_floor`, for callers that pass their own.
        if let Some(f) = relative_floor
            && !(f > 0.0 && f <= 1.0)
        {
            return Err(DynamicsError::Config {
                field: "std_floor".into(),
                why: format!("{f}: must be in (0, 1]"),
            });
        }
        if data.transitions() == 0 {
            return Err(DynamicsError::Dataset(
                "cannot fit normalisation on a dataset without transitions".into(),
            ));
        }
        let (o, a) = (data.obs_dim(), data.act_dim());
        let (obs_mean, obs_std) = mean_std(
            data.rollouts()
                .iter()
                .flat_map(|r| r.observations.chunks_exact(o)),
            o,
        );
        let (act_mean, act_std) = mean_std(
            data.rollouts()
                .iter()
                .flat_map(|r| r.actions.chunks_exact(a)),
            a,
        );
        let deltas = data.rollouts().iter().flat_map(|r| {
            r.observations
                .windows(2 * o)
                .step_by(o)
                .map(move |w| (0..o).map(|j| w[o + j] - w[j]).collect::<Vec<f64>>())
        });
        let (delta_mean, delta_std) = mean_std(deltas, o);
        let n = Normalizer {
            obs_mean,
            obs_std: stds_in_use(obs_std, relative_floor),
            act_mean,
            act_std: stds_in_use(act_std, relative_floor),
            delta_mean,
            delta_std: stds_in_use(delta_std, relative_floor),
        };
        // Finite data whose sums or squares overflow (values beyond ~1e154).
        n.validate(o, a).map_err(|e| {
            DynamicsError::Data(format!(
                "the data's values are too large to normalise ({e}; the sums of squares \
                 overflow)"
            ))
        })?;
        Ok(n)
    }

    /// The vectors by name, in the order of the struct's fields.
    pub fn fields(&self) -> [(&'static str, &[f64]); 6] {
        [
            ("obs_mean", &self.obs_mean),
            ("obs_std", &self.obs_std),
            ("act_mean", &self.act_mean),
            ("act_std", &self.act_std),
            ("delta_mean", &self.delta_mean),
            ("delta_std", &self.delta_std),
        ]
    }

    /// Checks that these statistics can be those of a model of `obs_dim` and `act_dim`, as a
    /// fit gives them: every vector of its width (`act_*` of `act_dim`, the others of
    /// `obs_dim`), every mean finite and at most [`MAX_STAT`] in magnitude, every std finite
    /// and within `[MIN_STD, MAX_STAT]` (never 0 or negative). What a loaded checkpoint or
    /// export must pass before the model uses it; the first problem found is returned.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<(), NormalizerError> {
        for (field, v) in self.fields() {
            let (dim, want) = if field.starts_with("act_") {
                ("act_dim", act_dim)
            } else {
                ("obs_dim", obs_dim)
            };
            if v.len() != want {
                return Err(NormalizerError::Length {
                    field,
                    len: v.len(),
                    dim,
                    want,
                });
            }
            let is_std = field.ends_with("_std");
            for (index, &value) in v.iter().enumerate() {
                let ok = if is_std {
                    (MIN_STD..=MAX_STAT).contains(&value)
                } else {
                    value.abs() <= MAX_STAT
                };
                if !ok {
                    return Err(if is_std {
                        NormalizerError::Std {
                            field,
                            index,
                            value,
                        }
                    } else {
                        NormalizerError::Mean {
                            field,
                            index,
                            value,
                        }
                    });
                }
            }
        }
        Ok(())
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_mean.len()
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_mean.len()
    }

    /// `(x - mean) / std` row by row, in the network's element type.
    pub(crate) fn normalize_into<T: Scalar>(
        x: &[f64],
        mean: &[f64],
        std: &[f64],
        out: &mut Vec<T>,
    ) {
        out.clear();
        let d = mean.len();
        out.extend(
            x.iter()
                .enumerate()
                .map(|(i, &v)| T::from_f64((v - mean[i % d]) / std[i % d])),
        );
    }

    /// `x * std + mean` row by row, back to observation units.
    pub(crate) fn denormalize<T: Scalar>(x: &[T], mean: &[f64], std: &[f64]) -> Vec<f64> {
        let d = mean.len();
        x.iter()
            .enumerate()
            .map(|(i, &v)| v.to_f64() * std[i % d] + mean[i % d])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Rollout;

    #[test]
    fn fits_means_and_stds() {
        let mut d = Dataset::new(2, 1);
        d.push(Rollout {
            observations: vec![0.0, 5.0, 2.0, 5.0, 4.0, 5.0],
            actions: vec![-1.0, 1.0],
            rewards: vec![0.0, 0.0],
        })
        .unwrap();
        let n = Normalizer::fit(&d).unwrap();
        assert_eq!(n.obs_mean, vec![2.0, 5.0]);
        assert!((n.obs_std[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(n.obs_std[1], 1.0, "a constant dimension gets std 1");
        assert_eq!(n.act_mean, vec![0.0]);
        assert_eq!(n.act_std, vec![1.0]);
        assert_eq!(n.delta_mean, vec![2.0, 0.0]);
        assert_eq!(n.delta_std, vec![1.0, 1.0]);
        assert!(Normalizer::fit(&Dataset::new(2, 1)).is_err());
    }

    #[test]
    fn a_relative_floor_lifts_only_the_small_stds_of_a_group() {
        let mut d = Dataset::new(3, 1);
        // Dimension 0 moves by 10, dimension 1 by 0.01, dimension 2 not at all.
        d.push(Rollout {
            observations: vec![0.0, 1.0, 7.0, 10.0, 1.01, 7.0, 20.0, 1.02, 7.0],
            actions: vec![-1.0, 1.0],
            rewards: vec![0.0, 0.0],
        })
        .unwrap();
        let plain = Normalizer::fit(&d).unwrap();
        let floored = Normalizer::fit_with_floor(&d, Some(0.1)).unwrap();
        assert!(plain.obs_std[1] < 0.01);
        assert_eq!(floored.obs_std[0], plain.obs_std[0]);
        assert_eq!(floored.obs_std[1], 0.1 * plain.obs_std[0]);
        assert_eq!((plain.obs_std[2], floored.obs_std[2]), (1.0, 1.0));
        // A floor outside (0, 1] is the config's error (it lifted every std, or none).
        for f in [0.0, 5.0, f64::NAN] {
            let e = Normalizer::fit_with_floor(&d, Some(f))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("`std_floor`") && e.contains("must be in (0, 1]"),
                "{e}"
            );
        }
        assert_eq!(floored.obs_mean, plain.obs_mean);
    }

    #[test]
    fn validation_refuses_what_no_fit_gives() {
        assert_eq!(MAX_STAT, f64::MAX.sqrt());
        let good = Normalizer::identity(2, 1);
        good.validate(2, 1).unwrap();
        assert!(matches!(
            good.validate(3, 1),
            Err(NormalizerError::Length {
                field: "obs_mean",
                len: 2,
                want: 3,
                ..
            })
        ));
        assert!(matches!(
            good.validate(2, 2),
            Err(NormalizerError::Length {
                field: "act_mean",
                dim: "act_dim",
                ..
            })
        ));
        let with = |f: fn(&mut Normalizer)| {
            let mut n = good.clone();
            f(&mut n);
            n.validate(2, 1).map_err(|e| e.to_string())
        };
        assert_eq!(
            with(|n| n.obs_std[1] = 0.0).unwrap_err(),
            "normalizer.obs_std[1] is 0.0: a std must be finite, at least 1e-8 and at most \
             1.3407807929942596e154"
        );
        assert!(with(|n| n.act_std[0] = -1.0).is_err());
        assert!(with(|n| n.delta_std[0] = f64::NAN).is_err());
        assert!(with(|n| n.delta_std[0] = MIN_STD * 0.5).is_err());
        assert!(with(|n| n.delta_std[0] = MIN_STD).is_ok());
        assert!(with(|n| n.obs_std[0] = MAX_STAT).is_ok());
        assert!(with(|n| n.obs_std[0] = 2.0 * MAX_STAT).is_err());
        assert_eq!(
            with(|n| n.obs_mean[0] = 1e308).unwrap_err(),
            "normalizer.obs_mean[0] is 1e308: a mean must be finite and at most \
             1.3407807929942596e154 in magnitude"
        );
        assert!(with(|n| n.delta_mean[1] = f64::INFINITY).is_err());
        assert!(with(|n| n.act_mean[0] = -MAX_STAT).is_ok());
    }
}
