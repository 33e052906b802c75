//! What both models are made of ([`Core`]): the network on its tape, normalisation and the
//! step's output map, the optimiser, batch preparation, the reward head, input checks and the
//! open-loop rollout. The two models differ only in their [`Dynamics`] (the control step and
//! the training loss), which these methods are given.
//!
//! A model works in normalised coordinates. One control step maps a normalised state `s̃`
//! and action `ã` to the next normalised state.

use dynode_autodiff::{
    Activation, Adam, Mlp, MlpConfig, Module, Param, Scalar, Tape, Var, clip_grad_norm,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::config::{Loss, ModelConfig, ModelKind};
use crate::dataset::{Dataset, Windows, check_finite};
use crate::error::{DynamicsError, Result};
use crate::model::{Dynamics, TrainMetrics};
use crate::normalize::{Normalizer, NormalizerError};

/// Inputs of one training step, normalised, as `f32`.
pub struct Prepared<T> {
    pub batch: usize,
    pub steps: usize,
    /// `[batch, obs]`, with training noise.
    pub start: Vec<T>,
    /// `steps x [batch, act]`.
    pub actions: Vec<T>,
    /// `steps x [batch, obs]`.
    pub targets: Vec<T>,
    /// `steps x [batch]`.
    pub rewards: Vec<T>,
    /// `steps x [batch]`: each transition's duration in seconds; empty for fixed-step data.
    pub dts: Vec<T>,
    /// `steps x [batch, obs]`: the state before each step (the start, then `targets` but the
    /// last), the reward head's input; empty without a reward head or for one-step windows.
    pub reward_states: Vec<T>,
}

impl<T: Scalar> Prepared<T> {
    /// Step `k`'s durations as a `[batch, 1]` column, `None` for fixed-step data.
    pub fn dt_at<'t>(&self, tape: &'t Tape<T>, k: usize) -> Option<Var<'t, T>> {
        let b = self.batch;
        (!self.dts.is_empty()).then(|| tape.constant(&self.dts[k * b..(k + 1) * b], b, 1))
    }
}

impl<T> Prepared<T> {
    fn empty(batch: usize, steps: usize) -> Self {
        Prepared {
            batch,
            steps,
            start: Vec::new(),
            actions: Vec::new(),
            targets: Vec::new(),
            rewards: Vec::new(),
            dts: Vec::new(),
            reward_states: Vec::new(),
        }
    }
}

/// What both models are made of.
pub struct Core<T: Scalar> {
    pub config: ModelConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub dt: f64,
    pub tape: Tape<T>,
    pub net: Mlp,
    pub reward: Option<Mlp>,
    pub adam: Adam<T>,
    pub norm: Normalizer,
    /// The step's output map: `s̃' = s̃ + shift + scale ⊙ net` (NN) or
    /// `ds̃/dt = shift + scale ⊙ f` (DyNODE); `None` when it is the identity.
    pub out_affine: Option<OutMap<T>>,
    pub rng: ChaCha8Rng,
    pub iteration: u64,
    /// The revision of the training rules the parameters were trained under: the config's
    /// own, or a restored checkpoint's (training then refuses if it is another).
    pub trained_under: u32,
    pub(crate) prepared: Prepared<T>,
}

/// The step's output map `shift + scale ⊙ y`, with `1 / scale` for the NN's loss targets.
pub struct OutMap<T> {
    pub shift: Vec<T>,
    pub scale: Vec<T>,
    pub inv_scale: Vec<T>,
}

/// Whether a model of `kind` learns a time derivative (its output map is per second).
pub fn per_second(kind: &ModelKind) -> bool {
    matches!(kind, ModelKind::DyNode { .. })
}

impl<T: Scalar> OutMap<T> {
    /// The output map of `norm` for a model of `obs_dim` and `act_dim` (`None`: the identity
    /// map of the identity normaliser), per second of `dt` when given (DyNODE). An error if
    /// `norm` fails [`Normalizer::validate`] or a coefficient of the map is not a finite,
    /// non-zero `T`.
    pub fn of(
        norm: &Normalizer,
        obs_dim: usize,
        act_dim: usize,
        dt: Option<f64>,
    ) -> Result<Option<Self>, NormalizerError> {
        norm.validate(obs_dim, act_dim)?;
        if *norm == Normalizer::identity(obs_dim, act_dim) {
            return Ok(None);
        }
        let per_time = dt.map_or(1.0, |dt| 1.0 / dt);
        let coefficient = |what: &'static str, v: &[f64], index: usize, nonzero: bool| {
            let ratio = v[index] / norm.obs_std[index] * per_time;
            let t = T::from_f64(ratio);
            // A scale also needs a finite inverse (the NN's loss targets divide by it).
            let ok = t.to_f64().is_finite()
                && (!nonzero || (t.to_f64() != 0.0 && (T::ONE / t).to_f64().is_finite()));
            if ok {
                Ok(t)
            } else {
                Err(NormalizerError::OutMap {
                    what,
                    index,
                    value: ratio,
                    per_second: dt.is_some(),
                    bits: 8 * std::mem::size_of::<T>(),
                })
            }
        };
        let shift = (0..obs_dim)
            .map(|j| coefficient("delta_mean", &norm.delta_mean, j, false))
            .collect::<Result<Vec<T>, _>>()?;
        let scale = (0..obs_dim)
            .map(|j| coefficient("delta_std", &norm.delta_std, j, true))
            .collect::<Result<Vec<T>, _>>()?;
        let inv_scale = scale.iter().map(|&s| T::ONE / s).collect();
        Ok(Some(OutMap {
            shift,
            scale,
            inv_scale,
        }))
    }
}

impl<T: Scalar> Core<T> {
    /// Builds the network (`obs + act -> hidden -> obs`) and the optional reward head.
    pub fn new(config: &ModelConfig, obs_dim: usize, act_dim: usize, env_dt: f64) -> Result<Self> {
        config.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(DynamicsError::Config {
                field: "obs_dim/act_dim".into(),
                why: format!("obs_dim {obs_dim}, act_dim {act_dim}: both must be >= 1"),
            });
        }
        let dt = config.dt.unwrap_or(env_dt);
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DynamicsError::Config {
                field: "dt".into(),
                why: format!("{dt}: the control interval must be finite and > 0"),
            });
        }
        let mut init_rng = ChaCha8Rng::seed_from_u64(config.seed);
        let tape = Tape::<T>::new();
        let net_cfg = MlpConfig::new(
            obs_dim + act_dim + usize::from(config.time_input),
            &config.hidden,
            obs_dim,
            config.activation(),
            Activation::Identity,
        )
        .with_init(config.init);
        let net = Mlp::try_new(&tape, "net", &net_cfg, &mut init_rng)?;
        let reward = match &config.reward_head {
            None => None,
            Some(r) => {
                let cfg = MlpConfig::new(
                    obs_dim + act_dim,
                    &r.hidden,
                    1,
                    r.activation,
                    r.output_activation,
                )
                .with_init(config.init);
                Some(Mlp::try_new(&tape, "reward", &cfg, &mut init_rng)?)
            }
        };
        let mut params = net.params();
        if let Some(r) = &reward {
            params.extend(r.params());
        }
        let adam = Adam::try_new(&tape, params, config.optimizer)?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(1);
        let mut core = Core {
            config: config.clone(),
            obs_dim,
            act_dim,
            dt,
            tape,
            net,
            reward,
            adam,
            norm: Normalizer::identity(obs_dim, act_dim),
            out_affine: None,
            rng,
            iteration: 0,
            trained_under: config.training_rules(),
            prepared: Prepared::empty(0, 0),
        };
        core.set_normalizer(Normalizer::identity(obs_dim, act_dim))
            .expect("the identity normaliser is valid");
        Ok(core)
    }

    pub fn params(&self) -> Vec<Param> {
        self.adam.params().to_vec()
    }

    /// Installs normalisation statistics and derives the step's output map from them, after
    /// checking them ([`OutMap::of`]); nothing changes if they are refused.
    pub fn set_normalizer(&mut self, norm: Normalizer) -> Result<(), NormalizerError> {
        self.out_affine = OutMap::of(
            &norm,
            self.obs_dim,
            self.act_dim,
            per_second(&self.config.kind).then_some(self.dt),
        )?;
        self.norm = norm;
        Ok(())
    }

    pub fn fit_normalizer(&mut self, data: &Dataset) -> Result<()> {
        self.check_dims(data.obs_dim(), data.act_dim())?;
        if self.config.normalize {
            let norm = Normalizer::fit_with_floor(data, self.config.std_floor)?;
            self.set_normalizer(norm).map_err(|e| {
                DynamicsError::Data(format!("the data's statistics cannot be used: {e}"))
            })?;
        }
        Ok(())
    }

    fn check_dims(&self, obs_dim: usize, act_dim: usize) -> Result<()> {
        if obs_dim != self.obs_dim || act_dim != self.act_dim {
            return Err(DynamicsError::Data(format!(
                "data has obs_dim {obs_dim}, act_dim {act_dim}; the model was built for \
                 obs_dim {}, act_dim {}",
                self.obs_dim, self.act_dim
            )));
        }
        Ok(())
    }

    /// `shift + scale ⊙ y` as recorded ops, or `y` for the identity map.
    pub fn out_map<'t>(&self, y: Var<'t, T>) -> Var<'t, T> {
        match &self.out_affine {
            None => y,
            Some(m) => {
                let t = y.tape();
                let n = self.obs_dim;
                y * t.constant(&m.scale, 1, n) + t.constant(&m.shift, 1, n)
            }
        }
    }

    /// The network on `concat(s̃, ã)`, or, for a model with
    /// [`time_input`](ModelConfig::time_input), on `concat(s̃, ã, dt / dt_model)` (`dt`: the
    /// `[batch, 1]` durations; `None`: the model's own `dt`, an input of 1).
    pub fn net_on<'t>(&self, s: Var<'t, T>, a: Var<'t, T>, dt: Option<Var<'t, T>>) -> Var<'t, T> {
        let t = s.tape();
        if !self.config.time_input {
            return self.net.forward(t.concat_cols(&[s, a]));
        }
        let rel = match dt {
            Some(d) => d.scale(T::from_f64(1.0 / self.dt)),
            None => t.constant(&vec![T::ONE; s.rows()], s.rows(), 1),
        };
        self.net.forward(t.concat_cols(&[s, a, rel]))
    }

    /// Normalised, noisy `f32` copies of a batch's arrays in the reusable buffers.
    fn prepare(&mut self, w: &Windows) -> Result<()> {
        self.check_windows(w)?;
        let n = &self.norm;
        let p = &mut self.prepared;
        p.batch = w.batch;
        p.steps = w.steps;
        Normalizer::normalize_into(&w.start, &n.obs_mean, &n.obs_std, &mut p.start);
        if self.config.state_noise_std > 0.0 {
            let noise = Normal::new(0.0, self.config.state_noise_std).expect("validated std");
            for (i, x) in p.start.iter_mut().enumerate() {
                let e: f64 = noise.sample(&mut self.rng);
                *x += T::from_f64(e / n.obs_std[i % self.obs_dim]);
            }
        }
        Normalizer::normalize_into(&w.actions, &n.act_mean, &n.act_std, &mut p.actions);
        Normalizer::normalize_into(&w.targets, &n.obs_mean, &n.obs_std, &mut p.targets);
        p.rewards.clear();
        p.rewards.extend(w.rewards.iter().map(|&r| T::from_f64(r)));
        p.dts.clear();
        p.dts.extend(w.dts.iter().map(|&d| T::from_f64(d)));
        p.reward_states.clear();
        if self.reward.is_some() && p.steps > 1 {
            // The state before each step: the start, then the recorded states.
            let before_last = (p.steps - 1) * p.batch * self.obs_dim;
            p.reward_states.extend_from_slice(&p.start);
            p.reward_states.extend_from_slice(&p.targets[..before_last]);
        }
        Ok(())
    }

    /// The reward head's MSE over every step of every window ([training rules] revision 2):
    /// step 0 on the window's (noisy) start, step `k >= 1` on the recorded state before it
    /// (`targets[k - 1]`). Revision 1 used step 0 only, so a reward that only ever comes on
    /// an episode's last transition (mountain car's goal) was never seen when windows are
    /// longer than one step (they never run past a terminal).
    ///
    /// [training rules]: crate::ModelConfig::training_rules
    fn reward_loss<'t>(&self, tape: &'t Tape<T>, p: &Prepared<T>) -> Option<Var<'t, T>> {
        let head = self.reward.as_ref()?;
        let (rows, o, a) = (p.batch * p.steps, self.obs_dim, self.act_dim);
        let states = if p.steps == 1 {
            &p.start
        } else {
            &p.reward_states
        };
        let s = tape.constant(states, rows, o);
        let act = tape.constant(&p.actions, rows, a);
        let r = tape.constant(&p.rewards, rows, 1);
        Some(
            (self.reward_of(head, tape.concat_cols(&[s, act])) - r)
                .square()
                .mean(),
        )
    }

    /// The reward head's prediction on `[s̃, ã]` rows: its output times the config's scale
    /// (no op for the reference code's 1, so that its results stay bit for bit).
    fn reward_of<'t>(&self, head: &Mlp, x: Var<'t, T>) -> Var<'t, T> {
        let y = head.forward(x);
        match self.config.reward_head.as_ref().map(|r| r.scale) {
            Some(scale) if scale != 1.0 => y.scale(T::from_f64(scale)),
            _ => y,
        }
    }

    /// [`DynamicsError::OtherTrainingRules`] if the parameters were trained under another
    /// revision of the training rules than this build gives the config (a restored
    /// checkpoint's): checked before a training step changes anything.
    pub fn check_trainable(&self) -> Result<()> {
        crate::checkpoint::trained_under(self.trained_under, &self.config)
    }

    /// One optimisation step: prepare, record the loss, backward, clip, Adam.
    pub fn train_on_batch(
        &mut self,
        w: &Windows,
        dynamics: &impl Dynamics,
    ) -> Result<TrainMetrics> {
        self.check_trainable()?;
        self.prepare(w)?;
        self.tape.reset();
        let tape = &self.tape;
        let (loss_v, reward_v) = {
            let loss = dynamics.loss(self, tape, &self.prepared)?;
            let reward = self.reward_loss(tape, &self.prepared);
            let total = match reward {
                Some(r) => loss + r,
                None => loss,
            };
            let values = (loss.item().to_f64(), reward.map(|r| r.item().to_f64()));
            tape.backward(total)
                .map_err(|source| DynamicsError::NonFiniteLoss {
                    iteration: self.iteration,
                    source,
                })?;
            values
        };
        let params = self.adam.params().to_vec();
        // Without clipping the norm is still measured (an infinite bound scales nothing), so
        // that training curves show gradient health in every run.
        let grad_norm = clip_grad_norm(
            &self.tape,
            &params,
            self.config.grad_clip.unwrap_or(f64::INFINITY),
        )?;
        self.adam
            .step(&self.tape)
            .map_err(|source| DynamicsError::NonFiniteLoss {
                iteration: self.iteration,
                source,
            })?;
        self.iteration += 1;
        Ok(TrainMetrics {
            iteration: self.iteration,
            loss: loss_v,
            reward_loss: reward_v,
            grad_norm,
        })
    }

    /// A batch's own consistency, its sizes against the model's, and at least one window of
    /// at least one step (the loss of nothing is not a number).
    fn check_windows(&self, w: &Windows) -> Result<()> {
        w.validate()?;
        self.check_dims(w.obs_dim, w.act_dim)?;
        if w.batch == 0 || w.steps == 0 {
            return Err(DynamicsError::Data(format!(
                "empty batch: {} windows of {} steps",
                w.batch, w.steps
            )));
        }
        Ok(())
    }

    /// A batch normalised without noise, in a fresh buffer.
    fn prepare_clean(&self, w: &Windows) -> Result<Prepared<T>> {
        self.check_windows(w)?;
        let n = &self.norm;
        let mut p = Prepared::empty(w.batch, w.steps);
        Normalizer::normalize_into(&w.start, &n.obs_mean, &n.obs_std, &mut p.start);
        Normalizer::normalize_into(&w.actions, &n.act_mean, &n.act_std, &mut p.actions);
        Normalizer::normalize_into(&w.targets, &n.obs_mean, &n.obs_std, &mut p.targets);
        p.dts.extend(w.dts.iter().map(|&d| T::from_f64(d)));
        Ok(p)
    }

    /// The loss on a batch, recording nothing and changing nothing (no noise either).
    pub fn loss_on_batch(&self, w: &Windows, dynamics: &impl Dynamics) -> Result<f64> {
        let p = self.prepare_clean(w)?;
        self.tape.no_grad(|| {
            dynamics
                .loss(self, &self.tape, &p)
                .map(|l| l.item().to_f64())
        })
    }

    /// The loss graph on a batch, recorded on the tape (no noise).
    pub fn training_loss<'t>(
        &'t self,
        w: &Windows,
        dynamics: &impl Dynamics,
    ) -> Result<Var<'t, T>> {
        let p = self.prepare_clean(w)?;
        dynamics.loss(self, &self.tape, &p)
    }

    fn check_batch(&self, obs: &[f64], actions: &[f64], batch: usize) -> Result<usize> {
        if batch == 0 || obs.len() != batch * self.obs_dim {
            return Err(DynamicsError::Data(format!(
                "observations: {} values for batch {batch} x obs_dim {}",
                obs.len(),
                self.obs_dim
            )));
        }
        let per_step = batch * self.act_dim;
        if actions.is_empty() || !actions.len().is_multiple_of(per_step) {
            return Err(DynamicsError::Data(format!(
                "actions: {} values is not a whole number of steps of batch {batch} x act_dim {}",
                actions.len(),
                self.act_dim
            )));
        }
        check_finite("observations", obs)?;
        check_finite("actions", actions)?;
        Ok(actions.len() / per_step)
    }

    /// Open-loop rollout; each control step in its own `no_grad` scope, so nothing
    /// accumulates on the tape however many steps it runs. `dts` (`steps x [batch]`): each
    /// step's duration; `None`: the model's `dt`.
    pub fn rollout(
        &self,
        obs: &[f64],
        actions: &[f64],
        dts: Option<&[f64]>,
        batch: usize,
        dynamics: &impl Dynamics,
    ) -> Result<Vec<f64>> {
        let steps = self.check_batch(obs, actions, batch)?;
        if let Some(d) = dts {
            if d.len() != steps * batch {
                return Err(DynamicsError::Data(format!(
                    "durations: {} values for {steps} steps x batch {batch}",
                    d.len()
                )));
            }
            crate::dataset::check_durations("durations", d)?;
        }
        let dts: Option<Vec<T>> = dts.map(|d| d.iter().map(|&v| T::from_f64(v)).collect());
        let (o, a) = (self.obs_dim, self.act_dim);
        let n = &self.norm;
        let mut s = Vec::new();
        Normalizer::normalize_into(obs, &n.obs_mean, &n.obs_std, &mut s);
        let mut act = Vec::new();
        Normalizer::normalize_into(actions, &n.act_mean, &n.act_std, &mut act);
        let mut out = Vec::with_capacity(steps * batch * o);
        for k in 0..steps {
            let next = self
                .tape
                .no_grad(|| -> Result<Vec<T>> {
                    let sv = self.tape.constant(&s, batch, o);
                    let av = self
                        .tape
                        .constant(&act[k * batch * a..(k + 1) * batch * a], batch, a);
                    let dv = dts
                        .as_ref()
                        .map(|d| self.tape.constant(&d[k * batch..(k + 1) * batch], batch, 1));
                    Ok(dynamics.step(self, sv, av, dv)?.to_vec())
                })
                .map_err(|e| match e {
                    DynamicsError::Ode(source) => DynamicsError::RolloutFailed {
                        iteration: self.iteration,
                        step: k,
                        source,
                    },
                    other => other,
                })?;
            if let Some(i) = next.iter().position(|v| !v.is_finite()) {
                return Err(DynamicsError::Diverged {
                    iteration: self.iteration,
                    step: k,
                    index: i,
                });
            }
            out.extend(Normalizer::denormalize(&next, &n.obs_mean, &n.obs_std));
            s = next;
        }
        Ok(out)
    }

    pub fn predict_reward(
        &self,
        obs: &[f64],
        actions: &[f64],
        batch: usize,
    ) -> Result<Option<Vec<f64>>> {
        let Some(head) = &self.reward else {
            return Ok(None);
        };
        if self.check_batch(obs, actions, batch)? != 1 {
            return Err(DynamicsError::Data(
                "predict_reward takes one step of actions".into(),
            ));
        }
        let n = &self.norm;
        let (mut s, mut act) = (Vec::new(), Vec::new());
        Normalizer::normalize_into(obs, &n.obs_mean, &n.obs_std, &mut s);
        Normalizer::normalize_into(actions, &n.act_mean, &n.act_std, &mut act);
        let r = self.tape.no_grad(|| {
            let t = &self.tape;
            let x = t.concat_cols(&[
                t.constant(&s, batch, self.obs_dim),
                t.constant(&act, batch, self.act_dim),
            ]);
            self.reward_of(head, x).to_vec()
        });
        Ok(Some(r.into_iter().map(T::to_f64).collect()))
    }

    pub fn num_parameters(&self) -> usize {
        self.params()
            .iter()
            .map(|&p| {
                let (r, c) = self.tape.param_shape(p);
                r * c
            })
            .sum()
    }
}

/// `mean |p - t|` or `mean (p - t)²`.
pub fn loss_between<'t, T: Scalar>(kind: Loss, pred: Var<'t, T>, target: Var<'t, T>) -> Var<'t, T> {
    let d = pred - target;
    match kind {
        Loss::L1 => d.abs().mean(),
        Loss::Mse => d.square().mean(),
    }
}

/// The mean over a window's `steps` of each step's loss, `step_loss(k)` for `k = 0..steps`,
/// summed in step order: the shape of both models' training losses.
pub fn mean_over_steps<'t, T: Scalar>(
    steps: usize,
    mut step_loss: impl FnMut(usize) -> Result<Var<'t, T>>,
) -> Result<Var<'t, T>> {
    let mut total = None;
    for k in 0..steps {
        let l = step_loss(k)?;
        total = Some(match total {
            None => l,
            Some(t) => t + l,
        });
    }
    let total = total.expect("steps >= 1, checked when preparing the batch");
    Ok(total.scale(T::from_f64(1.0 / steps as f64)))
}
