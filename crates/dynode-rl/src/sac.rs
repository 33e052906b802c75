//! The SAC update (Haarnoja et al. 2018, with the reference code's settings): one critic step
//! on the clipped double-Q soft targets, one actor step through the frozen critics, one
//! temperature step on `log α` towards the target entropy, then Polyak averaging of the
//! targets. Every network lives on one [`Tape`] that is reset (buffers kept) each update.
//!
//! The critic step takes its targets from outside ([`Sac::update_with_targets`]), so model-based
//! value expansion ([`crate::value_expansion`]) trains the same critics on its own targets;
//! [`Sac::update`] computes the plain one-step targets.

use dynode_autodiff::{Adam, AdamConfig, AdamState, Arrays, Module, Param, ParamSnapshot, Tape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::actor::Actor;
use crate::config::SacConfig;
use crate::critic::Critic;
use crate::error::{Result, RlError};
use crate::replay::Batch;

/// Rows the critic trains on, with their targets (computed without gradient).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CriticTargets {
    /// Rows.
    pub rows: usize,
    /// `[rows, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[rows, act_dim]`, policy space.
    pub actions: Vec<f32>,
    /// `[rows]`: the regression targets `y`.
    pub targets: Vec<f32>,
    /// `[rows]` weights of the squared errors, or empty for all ones. The loss is
    /// `mean_rows(w (Q - y)²)` per critic.
    pub weights: Vec<f32>,
}

/// What one update reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// `mean (Q1 - y)² + mean (Q2 - y)²` (weighted).
    pub critic_loss: f64,
    /// Mean of both critics over the rows.
    pub q_mean: f64,
    /// Mean target.
    pub target_mean: f64,
    /// The actor step, when one ran this update.
    pub actor: Option<ActorStats>,
}

/// The actor and temperature step's numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActorStats {
    /// `mean(α log π - min Q)`.
    pub actor_loss: f64,
    /// The temperature after the step.
    pub alpha: f64,
    /// `α (-mean log π - target entropy)`.
    pub alpha_loss: f64,
    /// `-mean log π`.
    pub entropy: f64,
}

/// Everything to restore a [`Sac`] exactly: all parameters, the three optimisers, the noise
/// RNG and the update count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacState {
    /// Actor, critics, targets and `log α`, in creation order.
    pub params: ParamSnapshot<f32>,
    /// The actor's Adam.
    pub actor_opt: AdamState<f32>,
    /// The critics' Adam.
    pub critic_opt: AdamState<f32>,
    /// The temperature's Adam.
    pub alpha_opt: AdamState<f32>,
    /// The noise RNG (reparameterisation samples in updates and imagination).
    pub noise_rng: ChaCha8Rng,
    /// Updates done.
    pub updates: u64,
}

impl SacState {
    /// Moves the parameters (`{prefix}.params.NAME`) and the three optimisers' moments
    /// (`{prefix}.actor_opt.m.I`, ...) into `arrays`, leaving the metadata.
    pub fn take_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        self.params
            .take_arrays(&format!("{prefix}.params"), arrays)?;
        for (name, opt) in self.optimizers() {
            opt.take_arrays(&format!("{prefix}.{name}"), arrays)?;
        }
        Ok(())
    }

    /// Takes back what [`take_arrays`](Self::take_arrays) moved out.
    pub fn put_arrays(&mut self, prefix: &str, arrays: &mut Arrays) -> Result<()> {
        self.params
            .put_arrays(&format!("{prefix}.params"), arrays)?;
        for (name, opt) in self.optimizers() {
            opt.put_arrays(&format!("{prefix}.{name}"), arrays)?;
        }
        Ok(())
    }

    fn optimizers(&mut self) -> [(&'static str, &mut AdamState<f32>); 3] {
        [
            ("actor_opt", &mut self.actor_opt),
            ("critic_opt", &mut self.critic_opt),
            ("alpha_opt", &mut self.alpha_opt),
        ]
    }
}

#[derive(Default)]
struct Scratch {
    next: Vec<f32>,
    rewards: Vec<f32>,
    not_done: Vec<f32>,
    actor_obs: Vec<f32>,
    noise: Vec<f32>,
    targets: CriticTargets,
}

/// A SAC agent: actor, twin critics with targets, temperature, optimisers.
pub struct Sac {
    tape: Tape<f32>,
    actor: Actor,
    critic: Critic,
    log_alpha: Param,
    actor_opt: Adam<f32>,
    critic_opt: Adam<f32>,
    alpha_opt: Adam<f32>,
    config: SacConfig,
    obs_dim: usize,
    act_dim: usize,
    target_entropy: f32,
    noise_rng: ChaCha8Rng,
    updates: u64,
    scratch: Scratch,
}

fn fill_noise(rng: &mut ChaCha8Rng, n: usize, out: &mut Vec<f32>) {
    out.clear();
    out.extend((0..n).map(|_| rng.sample::<f32, _>(StandardNormal)));
}

fn to_f32(src: &[f64], out: &mut Vec<f32>) {
    out.clear();
    out.extend(src.iter().map(|&v| v as f32));
}

fn non_finite(what: &str, update: u64) -> RlError {
    RlError::NonFinite {
        what: what.to_string(),
        update,
    }
}

/// [`RlError::Input`] unless a `rows x width` slice `name` of `op` has `len` values.
fn check_len(op: &str, name: &str, len: usize, rows: usize, width: usize) -> Result<()> {
    if len == rows * width {
        return Ok(());
    }
    Err(RlError::Input(format!(
        "{op}: `{name}` has {len} values, {rows} rows x {width} needs {}",
        rows * width
    )))
}

/// [`RlError::Input`] unless every array of `batch` fits its size with `obs_dim` `o` and
/// `act_dim` `a`.
pub(crate) fn check_batch(op: &str, batch: &Batch, o: usize, a: usize) -> Result<()> {
    let b = batch.size;
    if batch.obs.len() != b * o
        || batch.next_obs.len() != b * o
        || batch.actions.len() != b * a
        || batch.rewards.len() != b
        || batch.terminated.len() != b
    {
        return Err(RlError::Input(format!(
            "{op}: batch of {b} with obs_dim {o}, act_dim {a} has inconsistent sizes"
        )));
    }
    Ok(())
}

impl Sac {
    /// A new agent for observations of `obs_dim` and actions of `act_dim`; networks are
    /// initialised from `seed`.
    pub fn new(obs_dim: usize, act_dim: usize, config: &SacConfig, seed: u64) -> Result<Self> {
        if obs_dim == 0 || act_dim == 0 {
            return Err(RlError::Input(format!(
                "obs_dim {obs_dim}, act_dim {act_dim}: both must be >= 1"
            )));
        }
        config.validate()?;
        let mut init = ChaCha8Rng::seed_from_u64(seed);
        let tape = Tape::<f32>::new();
        let actor = Actor::new(
            &tape,
            obs_dim,
            act_dim,
            &config.hidden,
            config.activation,
            (config.log_std_min, config.log_std_max),
            &mut init,
        );
        let critic = Critic::new(
            &tape,
            obs_dim,
            act_dim,
            &config.hidden,
            config.activation,
            &mut init,
        );
        let log_alpha = tape.param("log_alpha", vec![config.init_temperature.ln() as f32], 1, 1);
        tape.set_trainable(log_alpha, config.learn_temperature);
        let actor_opt = Adam::try_new(&tape, actor.params(), AdamConfig::with_lr(config.actor_lr))?;
        let critic_opt = Adam::try_new(
            &tape,
            critic.online_params().to_vec(),
            AdamConfig::with_lr(config.critic_lr),
        )?;
        let alpha_opt = Adam::try_new(
            &tape,
            vec![log_alpha],
            AdamConfig {
                lr: config.alpha_lr,
                beta1: config.alpha_beta1,
                ..AdamConfig::default()
            },
        )?;
        let mut noise_rng = ChaCha8Rng::seed_from_u64(seed);
        noise_rng.set_stream(3);
        Ok(Sac {
            tape,
            actor,
            critic,
            log_alpha,
            actor_opt,
            critic_opt,
            alpha_opt,
            target_entropy: config.target_entropy.unwrap_or(-(act_dim as f64)) as f32,
            config: config.clone(),
            obs_dim,
            act_dim,
            noise_rng,
            updates: 0,
            scratch: Scratch::default(),
        })
    }

    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The config.
    pub fn config(&self) -> &SacConfig {
        &self.config
    }

    /// Updates done.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The temperature `α = exp(log α)`.
    pub fn alpha(&self) -> f64 {
        (self.tape.param_value(self.log_alpha)[0] as f64).exp()
    }

    /// The tape holding every network.
    pub fn tape(&self) -> &Tape<f32> {
        &self.tape
    }

    /// The actor.
    pub fn actor(&self) -> &Actor {
        &self.actor
    }

    /// The critics.
    pub fn critic(&self) -> &Critic {
        &self.critic
    }

    /// An action in `[-1, 1]^A` for one observation: `tanh(μ)` when `deterministic`, else a
    /// sample with noise from `rng`.
    pub fn act(
        &self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut ChaCha8Rng,
        out: &mut [f64],
    ) -> Result<()> {
        if obs.len() != self.obs_dim || out.len() != self.act_dim {
            return Err(RlError::Input(format!(
                "act: observation of {} values (obs_dim {}), action buffer of {} (act_dim {})",
                obs.len(),
                self.obs_dim,
                out.len(),
                self.act_dim
            )));
        }
        // A NaN would pass the ReLUs as 0 and come out as a finite action.
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(RlError::Input(format!(
                "act: observation[{i}] is {} (observations must be finite)",
                obs[i]
            )));
        }
        let o: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let noise: Vec<f32> = if deterministic {
            Vec::new()
        } else {
            (0..self.act_dim)
                .map(|_| rng.sample::<f32, _>(StandardNormal))
                .collect()
        };
        let tape = &self.tape;
        let a = tape.no_grad(|| {
            let x = tape.constant(&o, 1, self.obs_dim);
            if deterministic {
                self.actor.mean_action(x).to_vec()
            } else {
                self.actor.sample(x, &noise).0.to_vec()
            }
        });
        if let Some(i) = a.iter().position(|v| !v.is_finite()) {
            return Err(RlError::NonFinite {
                what: format!("policy action[{i}]"),
                update: self.updates,
            });
        }
        for (o, &v) in out.iter_mut().zip(&a) {
            *o = v as f64;
        }
        Ok(())
    }

    /// Policy samples at `rows` observations (no gradient; noise from the agent's noise RNG):
    /// actions `[rows, act_dim]` and log-probabilities `[rows]`.
    ///
    /// # Errors
    /// [`RlError::Input`] when `obs` is not `rows * obs_dim` long (nothing is sampled and the
    /// noise RNG is not advanced).
    pub fn sample_policy(
        &mut self,
        obs: &[f32],
        rows: usize,
        actions: &mut Vec<f32>,
        log_probs: &mut Vec<f32>,
    ) -> Result<()> {
        check_len("sample_policy", "obs", obs.len(), rows, self.obs_dim)?;
        fill_noise(
            &mut self.noise_rng,
            rows * self.act_dim,
            &mut self.scratch.noise,
        );
        let (tape, actor, noise) = (&self.tape, &self.actor, &self.scratch.noise);
        tape.no_grad(|| {
            let (a, lp) = actor.sample(tape.constant(obs, rows, self.obs_dim), noise);
            actions.clear();
            actions.extend_from_slice(&a.value());
            log_probs.clear();
            log_probs.extend_from_slice(&lp.value());
        });
        Ok(())
    }

    /// `min(Q1', Q2')` of the target critics at `rows` (observation, action) pairs.
    ///
    /// # Errors
    /// [`RlError::Input`] when `obs` is not `rows * obs_dim` or `actions` not
    /// `rows * act_dim` long.
    pub fn target_q(
        &self,
        obs: &[f32],
        actions: &[f32],
        rows: usize,
        out: &mut Vec<f32>,
    ) -> Result<()> {
        check_len("target_q", "obs", obs.len(), rows, self.obs_dim)?;
        check_len("target_q", "actions", actions.len(), rows, self.act_dim)?;
        let tape = &self.tape;
        tape.no_grad(|| {
            let x = tape.concat_cols(&[
                tape.constant(obs, rows, self.obs_dim),
                tape.constant(actions, rows, self.act_dim),
            ]);
            out.clear();
            out.extend_from_slice(&self.critic.target_min(x).value());
        });
        Ok(())
    }

    /// One SAC update on a minibatch of real transitions (one-step soft targets
    /// `y = r + γ (1 - terminated) (min Q'(s', a') - α log π(a'|s'))`, `a' ~ π(s')`).
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        let b = batch.size;
        check_batch("update", batch, self.obs_dim, self.act_dim)?;
        let mut t = std::mem::take(&mut self.scratch.targets);
        let mut next = std::mem::take(&mut self.scratch.next);
        let mut actor_obs = std::mem::take(&mut self.scratch.actor_obs);
        to_f32(&batch.next_obs, &mut next);
        to_f32(&batch.obs, &mut t.obs);
        to_f32(&batch.actions, &mut t.actions);
        self.scratch.rewards.clear();
        self.scratch
            .rewards
            .extend(batch.rewards.iter().map(|&r| r as f32));
        self.scratch.not_done.clear();
        self.scratch
            .not_done
            .extend(batch.terminated.iter().map(|&d| if d { 0.0 } else { 1.0 }));
        t.rows = b;
        t.weights.clear();
        self.soft_targets(&next, b, &mut t.targets);
        actor_obs.clone_from(&t.obs);
        let result = self.update_with_targets(&t, &actor_obs, b);
        self.scratch.targets = t;
        self.scratch.next = next;
        self.scratch.actor_obs = actor_obs;
        result
    }

    /// `y = r + γ notdone (min Q'(s', a') - α log π(a'|s'))` into `out`, with the rewards and
    /// `not_done` flags in the scratch buffers.
    fn soft_targets(&mut self, next: &[f32], rows: usize, out: &mut Vec<f32>) {
        let alpha = self.alpha() as f32;
        let gamma = self.config.gamma as f32;
        fill_noise(
            &mut self.noise_rng,
            rows * self.act_dim,
            &mut self.scratch.noise,
        );
        let s = &self.scratch;
        let tape = &self.tape;
        tape.no_grad(|| {
            let x = tape.constant(next, rows, self.obs_dim);
            let (a2, lp2) = self.actor.sample(x, &s.noise);
            let q = self.critic.target_min(tape.concat_cols(&[x, a2]));
            let (q, lp2) = (q.value(), lp2.value());
            out.clear();
            out.extend(
                (0..rows).map(|i| s.rewards[i] + gamma * s.not_done[i] * (q[i] - alpha * lp2[i])),
            );
        });
    }

    /// One update with given critic targets: a critic step on `targets`, then (every
    /// `actor_update_every` updates) an actor and temperature step on `actor_rows` states
    /// `actor_obs`, then (every `target_update_every`) Polyak averaging.
    pub fn update_with_targets(
        &mut self,
        targets: &CriticTargets,
        actor_obs: &[f32],
        actor_rows: usize,
    ) -> Result<UpdateStats> {
        let (o, a, n) = (self.obs_dim, self.act_dim, targets.rows);
        if targets.obs.len() != n * o
            || targets.actions.len() != n * a
            || targets.targets.len() != n
            || !(targets.weights.is_empty() || targets.weights.len() == n)
            || actor_obs.len() != actor_rows * o
            || n == 0
            || actor_rows == 0
        {
            return Err(RlError::Input(format!(
                "update_with_targets: {n} critic rows / {actor_rows} actor rows with \
                 inconsistent sizes"
            )));
        }
        let update = self.updates;
        if let Some(i) = targets.targets.iter().position(|v| !v.is_finite()) {
            return Err(non_finite(&format!("critic target {i}"), update));
        }
        let run_actor = update.is_multiple_of(self.config.actor_update_every);
        if run_actor {
            fill_noise(&mut self.noise_rng, actor_rows * a, &mut self.scratch.noise);
        }
        let alpha = self.alpha() as f32;
        self.tape.reset();
        let tape = &self.tape;
        let mut stats = UpdateStats::default();

        // Critic step.
        {
            let x = tape.concat_cols(&[
                tape.constant(&targets.obs, n, o),
                tape.constant(&targets.actions, n, a),
            ]);
            let (q1, q2) = self.critic.q(x);
            let y = tape.constant(&targets.targets, n, 1);
            let loss = if targets.weights.is_empty() {
                (q1 - y).square().mean() + (q2 - y).square().mean()
            } else {
                let w = tape.constant(&targets.weights, n, 1);
                ((q1 - y).square() * w).mean() + ((q2 - y).square() * w).mean()
            };
            stats.critic_loss = loss.item() as f64;
            let (v1, v2) = (q1.value(), q2.value());
            stats.q_mean = v1
                .iter()
                .zip(v2.iter())
                .map(|(&x, &y)| (x + y) as f64)
                .sum::<f64>()
                / (2 * n) as f64;
            drop((v1, v2));
            stats.target_mean = targets.targets.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
            tape.backward(loss)
                .map_err(|_| non_finite("critic loss", update))?;
            self.critic_opt.step(tape)?;
        }

        // Actor and temperature steps, through the frozen critics.
        if run_actor {
            self.critic.set_trainable(tape, false);
            let x = tape.constant(actor_obs, actor_rows, o);
            let (act, log_prob) = self.actor.sample(x, &self.scratch.noise);
            let (q1, q2) = self.critic.q(tape.concat_cols(&[x, act]));
            let loss = (log_prob.scale(alpha) - q1.minimum(q2)).mean();
            let backward = tape.backward(loss);
            self.critic.set_trainable(tape, true);
            backward.map_err(|_| non_finite("actor loss", update))?;
            self.actor_opt.step(tape)?;
            let mean_lp =
                log_prob.value().iter().map(|&v| v as f64).sum::<f64>() / actor_rows as f64;
            let gap = -mean_lp - self.target_entropy as f64;
            let mut alpha_loss = alpha as f64 * gap;
            if self.config.learn_temperature {
                let la = tape.var(self.log_alpha);
                let l = la.exp().scale(gap as f32);
                alpha_loss = l.item() as f64;
                tape.backward(l)
                    .map_err(|_| non_finite("temperature loss", update))?;
                self.alpha_opt.step(tape)?;
            }
            stats.actor = Some(ActorStats {
                actor_loss: loss.item() as f64,
                alpha: self.alpha(),
                alpha_loss,
                entropy: -mean_lp,
            });
        }

        if update.is_multiple_of(self.config.target_update_every) {
            self.critic.polyak(&self.tape, self.config.tau as f32)?;
        }
        self.updates += 1;
        Ok(stats)
    }

    /// Every parameter of the agent, in creation order.
    fn all_params(&self) -> Vec<Param> {
        self.tape.params()
    }

    /// The agent's full state (checkpoints).
    pub fn state(&self) -> SacState {
        SacState {
            params: self.tape.snapshot(&self.all_params()),
            actor_opt: self.actor_opt.state().clone(),
            critic_opt: self.critic_opt.state().clone(),
            alpha_opt: self.alpha_opt.state().clone(),
            noise_rng: self.noise_rng.clone(),
            updates: self.updates,
        }
    }

    /// Restores a state of an agent with the same sizes; checks everything before changing
    /// anything.
    pub fn load_state(&mut self, state: &SacState) -> Result<()> {
        let params = self.all_params();
        let mut actor_opt = Adam::try_new(
            &self.tape,
            self.actor_opt.params().to_vec(),
            *self.actor_opt.config(),
        )?;
        actor_opt.load_state(state.actor_opt.clone())?;
        let mut critic_opt = Adam::try_new(
            &self.tape,
            self.critic_opt.params().to_vec(),
            *self.critic_opt.config(),
        )?;
        critic_opt.load_state(state.critic_opt.clone())?;
        let mut alpha_opt = Adam::try_new(
            &self.tape,
            self.alpha_opt.params().to_vec(),
            *self.alpha_opt.config(),
        )?;
        alpha_opt.load_state(state.alpha_opt.clone())?;
        self.tape.restore(&params, &state.params)?;
        self.actor_opt = actor_opt;
        self.critic_opt = critic_opt;
        self.alpha_opt = alpha_opt;
        self.noise_rng = state.noise_rng.clone();
        self.updates = state.updates;
        Ok(())
    }
}
