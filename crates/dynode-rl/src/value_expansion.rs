//! Model-based value expansion (Feinberg et al. 2018) for SAC, with the TD-k trick.
//!
//! From each real transition `(s_0, a_0, r_0, s_1)` of a minibatch, imagine `H` steps with
//! the dynamics model and the current policy: `a_k ~ π(s_k)`, `s_{k+1} = f(s_k, a_k)`,
//! `r_k = r(s_k, a_k, s_{k+1})` for `k = 1..H` (the whole minibatch per model call). The soft
//! targets, for `t = 0..H`, are
//!
//! `y_t = r_t + γ c_{t+1} W_{t+1}`, with `W_k = y_k − α log π(a_k|s_k)` for `k = 1..H` and the
//! bootstrap `W_{H+1} = min Q'(s_{H+1}, a_{H+1}) − α log π(a_{H+1}|s_{H+1})`,
//!
//! i.e. discounted imagined rewards and entropy bonuses plus a discounted bootstrap from the
//! target critics; `c_k` is 0 after a terminal state (real or, optionally, imagined) and 1
//! otherwise. The critic trains on all `H + 1` pairs `(s_t, a_t)` towards their own `y_t`
//! (TD-k), pairs after a terminal state weighted 0. With `H = 0` this is SAC's target.

use std::sync::Mutex;

use dynode_dynamics::DynamicsModel;
use dynode_envs::Env;

use crate::config::{MveConfig, RewardSource};
use crate::error::{Result, RlError};
use crate::replay::{ActionScale, Batch};
use crate::sac::{CriticTargets, Sac, check_batch};

/// The quantities of one expansion for `batch` samples and horizon `horizon`, all arrays
/// step-major (`[step][sample]`):
#[derive(Clone, Copy, Debug)]
pub struct TdKTerms<'a> {
    /// `H`, imagined steps.
    pub horizon: usize,
    /// Samples.
    pub batch: usize,
    /// `(H + 1) x batch`: `r_0` (real) .. `r_H` (imagined).
    pub rewards: &'a [f32],
    /// `(H + 1) x batch`: `log π(a_k|s_k)` for `k = 1..H+1`.
    pub log_probs: &'a [f32],
    /// `(H + 1) x batch`: `c_k` for `k = 1..H+1` (1: not after a terminal state).
    pub alive: &'a [f32],
    /// `batch`: `min Q'(s_{H+1}, a_{H+1})`.
    pub bootstrap_q: &'a [f32],
}

/// The TD-k targets and weights of an expansion's `terms`, with temperature `alpha` and
/// discount `gamma`: writes `targets` (`(H + 1) x batch`, `y_0..y_H`) and `weights` (`1` for
/// `t = 0`, `c_t` after).
///
/// # Panics
/// When the lengths of `terms` do not fit its `horizon` and `batch`: `rewards`, `log_probs`
/// and `alive` must hold `(H + 1) x batch` values and `bootstrap_q` `batch` (a programming
/// error; [`expand`] always passes consistent terms).
pub fn td_k_targets(
    terms: &TdKTerms,
    alpha: f32,
    gamma: f32,
    targets: &mut Vec<f32>,
    weights: &mut Vec<f32>,
) {
    let TdKTerms {
        horizon: h,
        batch: b,
        rewards,
        log_probs,
        alive,
        bootstrap_q,
    } = *terms;
    let n = (h + 1) * b;
    assert!(
        rewards.len() == n && log_probs.len() == n && alive.len() == n && bootstrap_q.len() == b,
        "td_k_targets: horizon {h} and batch {b} need {n} rewards, log_probs and alive and {b} \
         bootstrap_q; got {}, {}, {} and {}",
        rewards.len(),
        log_probs.len(),
        alive.len(),
        bootstrap_q.len()
    );
    targets.clear();
    targets.resize(n, 0.0);
    weights.clear();
    weights.resize(n, 1.0);
    for i in 0..b {
        let mut w = bootstrap_q[i] - alpha * log_probs[h * b + i];
        for t in (0..=h).rev() {
            let y = rewards[t * b + i] + gamma * alive[t * b + i] * w;
            targets[t * b + i] = y;
            if t >= 1 {
                w = y - alpha * log_probs[(t - 1) * b + i];
                weights[t * b + i] = alive[(t - 1) * b + i];
            }
        }
    }
}

/// Reusable buffers of [`expand`].
#[derive(Default)]
pub struct ExpansionBuffers {
    state: Vec<f64>,
    state32: Vec<f32>,
    actions: Vec<f32>,
    log_prob: Vec<f32>,
    env_actions: Vec<f64>,
    reward: Vec<f64>,
    rewards: Vec<f32>,
    log_probs: Vec<f32>,
    alive: Vec<f32>,
    bootstrap: Vec<f32>,
    /// `H x [batch, obs_dim]`: the imagined states `s_1..s_H` (learned rewards).
    imagined_obs: Vec<f64>,
    /// `H x [batch, act_dim]`: their env actions.
    imagined_actions: Vec<f64>,
}

/// An error naming the first non-finite imagined reward of step `k`.
fn check_rewards(rewards: &[f64], k: usize, update: u64) -> Result<()> {
    match rewards.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(RlError::NonFinite {
            what: format!("imagined reward (step {k}, sample {i})"),
            update,
        }),
        None => Ok(()),
    }
}

/// What an expansion imagines in: the learned model, the env that provides the true reward
/// function (when the config's reward is [`RewardSource::Env`]) and the terminal-state test,
/// and the map from policy actions to env actions for the model.
#[derive(Clone, Copy)]
pub struct ImaginedWorld<'a> {
    /// The learned dynamics.
    pub model: &'a dyn DynamicsModel,
    /// An exact copy of `model` (same parameters and normaliser) that predicts the second
    /// half of every batch on a second thread, or `None` to predict on the calling thread.
    /// Each row's prediction does not depend on the rows beside it, so the results are
    /// bitwise those of `model` alone.
    pub twin: Option<&'a Mutex<Box<dyn DynamicsModel>>>,
    /// Reward function and terminal test.
    pub env: &'a dyn Env,
    /// Policy actions to env actions.
    pub scale: &'a ActionScale,
}

/// What a model computes per row: `predict` or `predict_reward`.
type RowMap = dyn Fn(&dyn DynamicsModel, &[f64], &[f64], usize) -> Result<Vec<f64>> + Sync;

impl ImaginedWorld<'_> {
    /// `f` on `rows` rows of `obs` and `actions`: on the model alone, or the first half on
    /// the model and the second half on the twin in a second thread.
    fn per_row(&self, f: &RowMap, obs: &[f64], actions: &[f64], rows: usize) -> Result<Vec<f64>> {
        let Some(twin) = self.twin.filter(|_| rows >= 2) else {
            return f(self.model, obs, actions, rows);
        };
        let half = rows / 2;
        let (od, ad) = (obs.len() / rows, actions.len() / rows);
        let (o1, o2) = obs.split_at(half * od);
        let (a1, a2) = actions.split_at(half * ad);
        let (first, second) = std::thread::scope(|scope| {
            let second = scope.spawn(|| {
                let twin = twin.lock().unwrap_or_else(|e| e.into_inner());
                f(twin.as_ref(), o2, a2, rows - half)
            });
            let first = f(self.model, o1, a1, half);
            (first, second.join())
        });
        let mut out = first?;
        match second {
            Ok(second) => out.extend(second?),
            Err(panic) => std::panic::resume_unwind(panic),
        }
        Ok(out)
    }

    /// Next states `[rows, obs_dim]` ([`DynamicsModel::predict`]).
    pub(crate) fn predict(&self, obs: &[f64], actions: &[f64], rows: usize) -> Result<Vec<f64>> {
        let f = |m: &dyn DynamicsModel, o: &[f64], a: &[f64], n: usize| Ok(m.predict(o, a, n)?);
        self.per_row(&f, obs, actions, rows)
    }

    /// Learned rewards `[rows]` ([`DynamicsModel::predict_reward`]).
    fn predict_reward(&self, obs: &[f64], actions: &[f64], rows: usize) -> Result<Vec<f64>> {
        let f = |m: &dyn DynamicsModel, o: &[f64], a: &[f64], n: usize| {
            m.predict_reward(o, a, n)?.ok_or_else(|| {
                RlError::Input("learned rewards need a model with a reward head".into())
            })
        };
        self.per_row(&f, obs, actions, rows)
    }
}

/// Imagines `cfg.horizon` steps in `world` from every transition of `batch` and writes the
/// TD-k critic rows and targets into `out` (`(H + 1) x batch` rows, real first).
pub fn expand(
    sac: &mut Sac,
    world: &ImaginedWorld,
    cfg: &MveConfig,
    batch: &Batch,
    buf: &mut ExpansionBuffers,
    out: &mut CriticTargets,
) -> Result<()> {
    let ImaginedWorld {
        model, env, scale, ..
    } = *world;
    let (h, b) = (cfg.horizon, batch.size);
    let (od, ad) = (sac.obs_dim(), sac.act_dim());
    if model.obs_dim() != od || model.act_dim() != ad {
        return Err(RlError::Input(format!(
            "expand: model for obs {} / act {}, agent for obs {od} / act {ad}",
            model.obs_dim(),
            model.act_dim()
        )));
    }
    scale.check_dim("expand", ad)?;
    check_batch("expand", batch, od, ad)?;
    let update = sac.updates();
    out.rows = (h + 1) * b;
    out.obs.clear();
    out.obs.extend(batch.obs.iter().map(|&v| v as f32));
    out.actions.clear();
    out.actions.extend(batch.actions.iter().map(|&v| v as f32));
    buf.rewards.clear();
    buf.rewards.extend(batch.rewards.iter().map(|&r| r as f32));
    buf.log_probs.clear();
    buf.alive.clear();
    buf.alive
        .extend(batch.terminated.iter().map(|&d| if d { 0.0 } else { 1.0 }));
    buf.state.clone_from(&batch.next_obs);
    buf.imagined_obs.clear();
    buf.imagined_actions.clear();
    let learned = cfg.reward == RewardSource::Learned;
    for k in 1..=h + 1 {
        buf.state32.clear();
        buf.state32.extend(buf.state.iter().map(|&v| v as f32));
        sac.sample_policy(&buf.state32, b, &mut buf.actions, &mut buf.log_prob)?;
        buf.log_probs.extend_from_slice(&buf.log_prob);
        if k == h + 1 {
            break;
        }
        out.obs.extend_from_slice(&buf.state32);
        out.actions.extend_from_slice(&buf.actions);
        scale.to_env_f32(&buf.actions, &mut buf.env_actions)?;
        let next = world.predict(&buf.state, &buf.env_actions, b)?;
        if let Some(i) = next.iter().position(|v| !v.is_finite()) {
            return Err(RlError::NonFinite {
                what: format!("imagined state (step {k}, element {i})"),
                update,
            });
        }
        if learned {
            // The learned reward is off the imagination chain: evaluated for all H steps
            // at once after it, as one stacked batch.
            buf.imagined_obs.extend_from_slice(&buf.state);
            buf.imagined_actions.extend_from_slice(&buf.env_actions);
        } else {
            buf.reward.clear();
            buf.reward.resize(b, 0.0);
            env.reward_batch(&buf.state, &buf.env_actions, &next, &mut buf.reward)?;
            check_rewards(&buf.reward, k, update)?;
            buf.rewards.extend(buf.reward.iter().map(|&r| r as f32));
        }
        let prev = (k - 1) * b;
        for i in 0..b {
            let mut c = buf.alive[prev + i];
            if cfg.imagined_termination && c > 0.0 && env.terminal(&next[i * od..(i + 1) * od])? {
                c = 0.0;
            }
            buf.alive.push(c);
        }
        buf.state = next;
    }
    if learned && h > 0 {
        let rewards = world.predict_reward(&buf.imagined_obs, &buf.imagined_actions, h * b)?;
        for (k, step) in rewards.chunks_exact(b).enumerate() {
            check_rewards(step, k + 1, update)?;
        }
        buf.rewards.extend(rewards.iter().map(|&r| r as f32));
    }
    sac.target_q(&buf.state32, &buf.actions, b, &mut buf.bootstrap)?;
    let terms = TdKTerms {
        horizon: h,
        batch: b,
        rewards: &buf.rewards,
        log_probs: &buf.log_probs,
        alive: &buf.alive,
        bootstrap_q: &buf.bootstrap,
    };
    td_k_targets(
        &terms,
        sac.alpha() as f32,
        sac.config().gamma as f32,
        &mut out.targets,
        &mut out.weights,
    );
    Ok(())
}
