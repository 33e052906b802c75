//! Run configuration: the algorithm, SAC's hyper-parameters, value expansion, the model and its
//! training schedule. Serialisable (`deny_unknown_fields`, every field optional with the
//! reference code's default) and validated with errors naming the field.

use dynode_autodiff::Activation;
use dynode_dynamics::{ModelConfig, ModelKind, RewardHeadConfig};
use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError};

/// Which algorithm a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algorithm {
    /// Soft actor-critic, model-free.
    Sac,
    /// SAC with model-based value expansion, the model being the one-step NN baseline.
    MveSac,
    /// SAC with model-based value expansion, the model being DyNODE.
    DynodeSac,
}

impl Algorithm {
    /// `sac`, `mve-sac` or `dynode-sac`.
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Sac => "sac",
            Algorithm::MveSac => "mve-sac",
            Algorithm::DynodeSac => "dynode-sac",
        }
    }

    /// Parses `sac`, `mve-sac` or `dynode-sac` (also with `_`).
    pub fn parse(name: &str) -> Result<Self> {
        match name.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "sac" => Ok(Algorithm::Sac),
            "mve-sac" => Ok(Algorithm::MveSac),
            "dynode-sac" => Ok(Algorithm::DynodeSac),
            other => Err(RlError::Config {
                field: "algorithm".into(),
                why: format!("unknown algorithm {other:?}; known: sac, mve-sac, dynode-sac"),
            }),
        }
    }

    /// Whether the algorithm learns a dynamics model and expands values with it.
    pub fn uses_model(self) -> bool {
        self != Algorithm::Sac
    }
}

/// SAC's networks and update (defaults: the DyNODE reference code).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden widths of the actor and of each critic (2 x 256).
    pub hidden: Vec<usize>,
    /// Hidden activation (ReLU).
    pub activation: Activation,
    /// Transitions per update (128).
    pub batch_size: usize,
    /// Actor learning rate (1e-3).
    pub actor_lr: f64,
    /// Critic learning rate (1e-3).
    pub critic_lr: f64,
    /// Temperature learning rate (1e-4).
    pub alpha_lr: f64,
    /// Adam's beta1 for the temperature (0.5).
    pub alpha_beta1: f64,
    /// Polyak rate of the target critics (0.01).
    pub tau: f64,
    /// Discount (0.99).
    pub gamma: f64,
    /// Initial temperature alpha (0.1).
    pub init_temperature: f64,
    /// Learn the temperature (optimise log alpha) towards the target entropy (true).
    pub learn_temperature: bool,
    /// Target entropy; `None`: `-|A|`.
    pub target_entropy: Option<f64>,
    /// Lower bound of the actor's log-std (-10).
    pub log_std_min: f64,
    /// Upper bound of the actor's log-std (2).
    pub log_std_max: f64,
    /// Update the actor and temperature every this many critic updates (1).
    pub actor_update_every: u64,
    /// Polyak-update the targets every this many critic updates (1).
    pub target_update_every: u64,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            activation: Activation::Relu,
            batch_size: 128,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            alpha_lr: 1e-4,
            alpha_beta1: 0.5,
            tau: 0.01,
            gamma: 0.99,
            init_temperature: 0.1,
            learn_temperature: true,
            target_entropy: None,
            log_std_min: -10.0,
            log_std_max: 2.0,
            actor_update_every: 1,
            target_update_every: 1,
        }
    }
}

/// Where imagined transitions get their rewards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardSource {
    /// The environment's reward function [`Env::reward_batch`](dynode_envs::Env::reward_batch)
    /// evaluated on the imagined observations.
    Env,
    /// The model's learned reward head (the reference code); the model config gets the
    /// default [`RewardHeadConfig`] when it has none.
    Learned,
}

/// Model-based value expansion (Feinberg et al. 2018).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MveConfig {
    /// Imagined steps `H` (10).
    pub horizon: usize,
    /// Environment steps before value expansion starts (the model's warm-up, 5000); before
    /// that, the critic trains with plain SAC targets.
    pub start_step: u64,
    /// Rewards of imagined steps (learned head, as the reference code).
    pub reward: RewardSource,
    /// Stop imagined trajectories at states the env's [`Env::terminal`](dynode_envs::Env::terminal)
    /// calls terminal (true; no effect on envs without terminal states).
    pub imagined_termination: bool,
    /// The learned reward head's [`scale`](dynode_dynamics::RewardHeadConfig::scale) (the preset
    /// head's or a configured one's): `None` leaves it (1 for the preset, the reference code's
    /// tanh head, which predicts rewards in `[-1, 1]`). A task whose rewards the head cannot
    /// reach ([`Env::reward_range`](dynode_envs::Env::reward_range)) is refused by
    /// [`Trainer::new`](crate::Trainer::new) with the scale it needs (mountain car: 100).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reward_scale: Option<f64>,
}

impl SacConfig {
    /// Checks every value; the error names the field (relative to this config: `tau`, which
    /// [`RlConfig::validate`] reports as `sac.tau`).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, why: String| {
            Err(RlError::Config {
                field: field.into(),
                why,
            })
        };
        let s = self;
        if s.hidden.is_empty() || s.hidden.contains(&0) {
            return bad(
                "hidden",
                format!("{:?}: need at least one layer, none of width 0", s.hidden),
            );
        }
        if s.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        for (field, v) in [
            ("actor_lr", s.actor_lr),
            ("critic_lr", s.critic_lr),
            ("alpha_lr", s.alpha_lr),
            ("init_temperature", s.init_temperature),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("{v}: must be finite and > 0"));
            }
        }
        if !(0.0..1.0).contains(&s.alpha_beta1) {
            return bad(
                "alpha_beta1",
                format!("{}: must be in [0, 1)", s.alpha_beta1),
            );
        }
        if !(s.tau > 0.0 && s.tau <= 1.0) {
            return bad("tau", format!("{}: must be in (0, 1]", s.tau));
        }
        if !(s.gamma >= 0.0 && s.gamma <= 1.0) {
            return bad("gamma", format!("{}: must be in [0, 1]", s.gamma));
        }
        if let Some(h) = s.target_entropy
            && !h.is_finite()
        {
            return bad("target_entropy", format!("{h}: must be finite"));
        }
        if !(s.log_std_min.is_finite()
            && s.log_std_max.is_finite()
            && s.log_std_min < s.log_std_max)
        {
            return bad(
                "log_std_min",
                format!(
                    "[{}, {}]: need finite log_std_min < log_std_max",
                    s.log_std_min, s.log_std_max
                ),
            );
        }
        if s.actor_update_every == 0 {
            return bad("actor_update_every", "must be at least 1".into());
        }
        if s.target_update_every == 0 {
            return bad("target_update_every", "must be at least 1".into());
        }
        Ok(())
    }
}

impl Default for MveConfig {
    fn default() -> Self {
        MveConfig {
            horizon: 10,
            start_step: 5000,
            reward: RewardSource::Learned,
            imagined_termination: true,
            reward_scale: None,
        }
    }
}

/// When the dynamics model trains on the replay buffer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelTrainingConfig {
    /// Train every this many environment steps (250).
    pub every: u64,
    /// Gradient steps each time (125).
    pub steps: usize,
    /// Gradient steps of the first training, when learning starts (1000). The normaliser is
    /// fitted on the replay buffer just before it.
    pub warmup_steps: usize,
}

impl Default for ModelTrainingConfig {
    fn default() -> Self {
        ModelTrainingConfig {
            every: 250,
            steps: 125,
            warmup_steps: 1000,
        }
    }
}

/// Evaluation episodes (deterministic policy `tanh(mean)`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyEvalConfig {
    /// Evaluate every this many environment steps (10,000; 0: never during training).
    pub every: u64,
    /// Episodes per evaluation (5).
    pub episodes: usize,
    /// Seed of the evaluation episodes' initial states (the same set every time).
    pub seed: u64,
}

impl Default for PolicyEvalConfig {
    fn default() -> Self {
        PolicyEvalConfig {
            every: 10_000,
            episodes: 5,
            seed: 1_000_003,
        }
    }
}

/// A whole run's configuration. Defaults follow the DyNODE reference code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RlConfig {
    /// `sac`, `mve-sac` or `dynode-sac`.
    pub algorithm: Algorithm,
    /// Seed of everything (network init, exploration, sampling, episodes).
    pub seed: u64,
    /// Environment steps of a run ([`Trainer::train`](crate::Trainer::train)), 100,000.
    pub total_steps: u64,
    /// Replay buffer capacity in transitions (100,000).
    pub replay_capacity: usize,
    /// Uniform random actions for this many first steps (1000).
    pub initial_random_steps: u64,
    /// Hold each initial random action for this many steps (1: a new one every step). Held
    /// actions explore like a slow random force: on mountain car, 25 reaches the goal in ~90%
    /// of random episodes, 1 almost never, which is what SAC needs to ever see the reward.
    pub initial_action_repeat: u64,
    /// Updates start after this many steps (1000).
    pub learning_starts: u64,
    /// SAC updates per environment step, the update-to-data ratio (1).
    pub updates_per_step: usize,
    /// Record training metrics every this many updates (1: every update).
    pub log_every: u64,
    /// SAC.
    pub sac: SacConfig,
    /// Value expansion (ignored by `sac`).
    pub mve: MveConfig,
    /// The dynamics model; `None`: [`ModelConfig::nn`] for `mve-sac`,
    /// [`ModelConfig::dynode_rk4`] for `dynode-sac` (ignored by `sac`).
    pub model: Option<ModelConfig>,
    /// The model's training schedule.
    pub model_training: ModelTrainingConfig,
    /// Evaluation.
    pub eval: PolicyEvalConfig,
    /// Threads for the large matrix products of the agent and the model
    /// ([`Tape::set_matmul_threads`](dynode_autodiff::Tape::set_matmul_threads)); results are
    /// bitwise the same for every value. 1 (the default) when runs share the cores (sweeps);
    /// 2 speeds up a lone run on a 2-core machine. Which products split is measured on the
    /// machine ([`ParallelPlan`](dynode_autodiff::ParallelPlan)).
    pub matmul_threads: usize,
    /// With `matmul_threads >= 2`: whether a twin of the model predicts half of every
    /// imagined batch on a second thread (bitwise the same results either way).
    pub twin: TwinPolicy,
}

/// Whether a run with `matmul_threads >= 2` predicts imagined batches on two threads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TwinPolicy {
    /// Timed when the run starts (one imagined batch predicted alone and split, best of
    /// several rounds): the twin is kept only when it is at least 10% faster, so a busy or
    /// virtualised second core does not slow the run down.
    #[default]
    Measure,
    /// Always split (e.g. to test the twin path).
    Always,
    /// Never split.
    Never,
}

impl Default for RlConfig {
    fn default() -> Self {
        RlConfig {
            algorithm: Algorithm::Sac,
            seed: 0,
            total_steps: 100_000,
            replay_capacity: 100_000,
            initial_random_steps: 1000,
            initial_action_repeat: 1,
            learning_starts: 1000,
            updates_per_step: 1,
            log_every: 1,
            sac: SacConfig::default(),
            mve: MveConfig::default(),
            model: None,
            model_training: ModelTrainingConfig::default(),
            eval: PolicyEvalConfig::default(),
            matmul_threads: 1,
            twin: TwinPolicy::Measure,
        }
    }
}

impl RlConfig {
    /// The defaults for `algorithm`.
    pub fn new(algorithm: Algorithm) -> Self {
        RlConfig {
            algorithm,
            ..Self::default()
        }
    }

    /// The model config in effect (`None` for `sac`): the configured one or the algorithm's
    /// preset, with a reward head added when rewards are learned.
    pub fn model_config(&self) -> Option<ModelConfig> {
        let mut m = match (self.algorithm, &self.model) {
            (Algorithm::Sac, _) => return None,
            (_, Some(m)) => m.clone(),
            (Algorithm::MveSac, None) => ModelConfig::nn(),
            (Algorithm::DynodeSac, None) => ModelConfig::dynode_rk4(),
        };
        if self.mve.reward == RewardSource::Learned && m.reward_head.is_none() {
            m.reward_head = Some(RewardHeadConfig::default());
        }
        if let (Some(scale), Some(head)) = (self.mve.reward_scale, m.reward_head.as_mut()) {
            head.scale = scale;
        }
        if self.model.is_none() {
            m.seed = self.seed.wrapping_add(17);
        }
        Some(m)
    }

    /// Whether the learned reward head can predict every reward of an env whose rewards lie
    /// in `range` ([`Env::reward_range`](dynode_envs::Env::reward_range)): `Err` naming
    /// `mve.reward_scale`, with why and the scale that would ([`Self::covering_reward_scale`]),
    /// when it cannot. Nothing to check without a learned reward or a declared range.
    pub fn check_reward_range(&self, range: Option<(f64, f64)>) -> Result<()> {
        let Some((head, (lo, hi))) = self.uncovered_reward_head(range) else {
            return Ok(());
        };
        let (can_lo, can_hi) = head.range();
        let remedy = match self.covering_reward_scale(range) {
            Some(scale) => {
                format!("set mve.reward_scale to at least {scale} (or use mve.reward: env)")
            }
            None => format!(
                "no scale helps ({:?} has the wrong sign): use another output activation, or \
                 mve.reward: env",
                head.output_activation
            ),
        };
        Err(RlError::Config {
            field: "mve.reward_scale".into(),
            why: format!(
                "the learned reward head predicts rewards in [{can_lo}, {can_hi}] ({:?} output \
                 times scale {}), but the env's rewards lie in [{lo}, {hi}]: {remedy}",
                head.output_activation, head.scale
            ),
        })
    }

    /// The smallest [`MveConfig::reward_scale`] whose head covers rewards in `range`, when the
    /// head in effect does not and a scale can (`None` otherwise: covered, nothing learned or
    /// declared, or an output activation of the wrong sign).
    pub fn covering_reward_scale(&self, range: Option<(f64, f64)>) -> Option<f64> {
        let (head, (lo, hi)) = self.uncovered_reward_head(range)?;
        let (act_lo, act_hi) = head.output_activation.range();
        if (lo < 0.0 && act_lo >= 0.0) || (hi > 0.0 && act_hi <= 0.0) {
            return None;
        }
        let needs_hi = if hi > 0.0 { hi / act_hi } else { 0.0 };
        let needs_lo = if lo < 0.0 { lo / act_lo } else { 0.0 };
        Some(needs_hi.max(needs_lo))
    }

    /// The learned reward head value expansion uses, with `range`, when the head cannot
    /// predict all of `range` (`None`: covered, rewards not learned, or no range declared).
    fn uncovered_reward_head(
        &self,
        range: Option<(f64, f64)>,
    ) -> Option<(RewardHeadConfig, (f64, f64))> {
        let (lo, hi) = range?;
        let head = match self.model_config() {
            Some(m) if self.mve.reward == RewardSource::Learned => m.reward_head?,
            _ => return None,
        };
        let (can_lo, can_hi) = head.range();
        (lo < can_lo || can_hi < hi).then_some((head, (lo, hi)))
    }

    /// Checks the memory the sizes imply ([`dynode_dynamics::limits`]): the networks, one
    /// update's activations, the replay buffer, value expansion and the metrics records.
    fn validate_sizes(&self, model: Option<&ModelConfig>) -> Result<()> {
        use dynode_dynamics::limits::{
            ACTIVATION_BYTES, ROW_BYTES, TRANSITION_BYTES, check, check_mlp, mlp_units, product,
        };
        let config = |(field, why): (String, String)| RlError::Config { field, why };
        let s = &self.sac;
        // The actor, two critics and their two targets.
        check_mlp("sac.hidden", &s.hidden, NETWORKS).map_err(config)?;
        let units = mlp_units(&s.hidden);
        let batch = s.batch_size as u128;
        check(
            product(&[batch, NETWORKS, units, ACTIVATION_BYTES]),
            "activations per update",
            || format!("{batch} transitions x {NETWORKS} networks x {units} units"),
        )
        .map_err(|why| config(("sac.batch_size".into(), why)))?;
        let capacity = self.replay_capacity as u128;
        check(
            product(&[capacity, TRANSITION_BYTES]),
            "replay buffer",
            || format!("{capacity} transitions"),
        )
        .map_err(|why| config(("replay_capacity".into(), why)))?;
        let records = product(&[
            self.total_steps as u128,
            self.updates_per_step as u128,
            TRAIN_METRICS,
        ]) / self.log_every as u128;
        check(product(&[records, ROW_BYTES]), "metrics records", || {
            format!(
                "{} env steps x {} updates per step x {TRAIN_METRICS} metrics every log_every \
                 = {} updates",
                self.total_steps, self.updates_per_step, self.log_every
            )
        })
        .map_err(|why| config(("total_steps".into(), why)))?;
        if let Some(m) = model {
            // Each imagined step: the model, then the actor and the critics on its output.
            let per_step = (m.evaluations_per_window() / m.window().max(1) as u128)
                .max(1)
                .saturating_mul(mlp_units(&m.hidden))
                .saturating_add(NETWORKS.saturating_mul(units));
            let h = self.mve.horizon as u128;
            check(
                product(&[batch, h, per_step, ACTIVATION_BYTES]),
                "activations per value-expansion update",
                || format!("{batch} transitions x {h} imagined steps x {per_step} units"),
            )
            .map_err(|why| config(("mve.horizon".into(), why)))?;
        }
        Ok(())
    }

    /// Checks every value; the error names the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, why: String| {
            Err(RlError::Config {
                field: field.into(),
                why,
            })
        };
        if self.total_steps == 0 {
            return bad("total_steps", "must be at least 1".into());
        }
        if self.updates_per_step == 0 {
            return bad(
                "updates_per_step",
                "must be at least 1 (0 would never update the agent)".into(),
            );
        }
        if self.initial_action_repeat == 0 {
            return bad("initial_action_repeat", "must be at least 1".into());
        }
        if self.matmul_threads == 0 {
            return bad("matmul_threads", "must be at least 1".into());
        }
        let s = &self.sac;
        s.validate().map_err(|e| e.within("sac"))?;
        if self.replay_capacity < s.batch_size {
            return bad(
                "replay_capacity",
                format!(
                    "{}: must hold at least one batch ({})",
                    self.replay_capacity, s.batch_size
                ),
            );
        }
        if self.learning_starts == 0 {
            return bad(
                "learning_starts",
                "must be at least 1 (the first update needs data)".into(),
            );
        }
        // Updates run at the steps `learning_starts..=total_steps` (the step counts the
        // transition just taken), so beyond the end no update would ever run.
        if self.learning_starts > self.total_steps {
            return bad(
                "learning_starts",
                format!(
                    "{}: beyond total_steps ({}), no update would run",
                    self.learning_starts, self.total_steps
                ),
            );
        }
        if self.log_every == 0 {
            return bad("log_every", "must be at least 1".into());
        }
        if self.eval.every > 0 && self.eval.episodes == 0 {
            return bad(
                "eval.episodes",
                "must be at least 1 when eval.every > 0".into(),
            );
        }
        if let Some(scale) = self.mve.reward_scale
            && !(scale.is_finite() && scale > 0.0)
        {
            return bad(
                "mve.reward_scale",
                format!("{scale}: must be finite and > 0"),
            );
        }
        if let Some(m) = self.model_config() {
            match (self.algorithm, &m.kind) {
                (Algorithm::MveSac, ModelKind::DyNode { .. }) => {
                    return bad(
                        "model.kind",
                        "mve-sac uses the NN baseline (kind Nn); use dynode-sac for DyNODE".into(),
                    );
                }
                (Algorithm::DynodeSac, ModelKind::Nn) => {
                    return bad(
                        "model.kind",
                        "dynode-sac uses a DyNODE model (kind DyNode); use mve-sac for the NN"
                            .into(),
                    );
                }
                _ => {}
            }
            m.validate().map_err(|e| RlError::from(e).within("model"))?;
            if self.model_training.every == 0 {
                return bad("model_training.every", "must be at least 1".into());
            }
            if self.model_training.steps == 0 && self.model_training.warmup_steps == 0 {
                return bad(
                    "model_training.steps",
                    "model_training.steps and warmup_steps are both 0: the model would never \
                     train"
                        .into(),
                );
            }
            // Expansion starts at the first update at or after `mve.start_step`: beyond the
            // last update the run would be plain SAC with a model trained for nothing.
            if self.mve.start_step > self.total_steps {
                return bad(
                    "mve.start_step",
                    format!(
                        "{}: beyond total_steps ({}), value expansion would never start (use \
                         algorithm sac for no expansion)",
                        self.mve.start_step, self.total_steps
                    ),
                );
            }
            if self.mve.horizon == 0 {
                return bad(
                    "mve.horizon",
                    "must be at least 1 (use algorithm sac for no expansion)".into(),
                );
            }
        }
        self.validate_sizes(self.model_config().as_ref())
    }
}

/// Networks of SAC whose size scales with `sac.hidden`: the actor, two critics, two targets.
const NETWORKS: u128 = 5;

/// Training metrics recorded per logged update (see [`crate::metrics`]).
const TRAIN_METRICS: u128 = 7;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_reference_settings() {
        let c = RlConfig::default();
        c.validate().unwrap();
        assert_eq!(c.sac.hidden, vec![256, 256]);
        assert_eq!(c.sac.batch_size, 128);
        assert_eq!((c.sac.tau, c.sac.gamma), (0.01, 0.99));
        assert_eq!((c.sac.alpha_lr, c.sac.alpha_beta1), (1e-4, 0.5));
        assert_eq!(c.replay_capacity, 100_000);
        assert_eq!(c.initial_random_steps, 1000);
        assert_eq!(c.mve.horizon, 10);
        for a in [Algorithm::MveSac, Algorithm::DynodeSac] {
            let c = RlConfig::new(a);
            c.validate().unwrap();
            assert!(c.model_config().unwrap().reward_head.is_some());
        }
    }

    #[test]
    fn sizes_that_need_too_much_memory_name_the_field() {
        let field = |c: &RlConfig| match c.validate() {
            Err(RlError::Config { field, why }) => {
                assert!(why.contains("limit: 8 GiB"), "{field}: {why}");
                field
            }
            other => panic!("{other:?}"),
        };
        let c = RlConfig {
            replay_capacity: 1_000_000_000,
            ..RlConfig::default()
        };
        assert_eq!(field(&c), "replay_capacity");
        let mut c = RlConfig::default();
        c.sac.batch_size = 100_000_000;
        c.replay_capacity = 100_000_000;
        assert_eq!(field(&c), "sac.batch_size");
        let mut c = RlConfig::default();
        c.sac.hidden = vec![100_000, 100_000];
        assert_eq!(field(&c), "sac.hidden[0]");
        let c = RlConfig {
            total_steps: 1_000_000_000_000,
            ..RlConfig::default()
        };
        assert_eq!(field(&c), "total_steps");
        let mut c = RlConfig::new(Algorithm::MveSac);
        c.mve.horizon = 1_000_000;
        assert_eq!(field(&c), "mve.horizon");
        let mut c = RlConfig::new(Algorithm::DynodeSac);
        c.model = Some(ModelConfig {
            hidden: vec![1 << 20; 3],
            ..ModelConfig::dynode_rk4()
        });
        assert_eq!(field(&c), "model.hidden[0]");
        // Value expansion with the paper's sizes is far below the limit.
        RlConfig::new(Algorithm::DynodeSac).validate().unwrap();
    }

    /// A schedule whose updates, or whose value expansion, would start after the run's last
    /// step trains nothing (or is plain SAC under another name): refused; at the last step
    /// itself it still runs once.
    #[test]
    fn schedules_beyond_the_run_are_refused() {
        let field = |c: &RlConfig| match c.validate() {
            Err(RlError::Config { field, why }) => {
                assert!(why.contains("beyond total_steps (400)"), "{field}: {why}");
                field
            }
            other => panic!("{other:?}"),
        };
        let short = RlConfig {
            total_steps: 400,
            learning_starts: 401,
            ..RlConfig::default()
        };
        assert_eq!(field(&short), "learning_starts");
        RlConfig {
            learning_starts: 400,
            ..short.clone()
        }
        .validate()
        .unwrap();
        let mut c = RlConfig {
            learning_starts: 100,
            ..short.clone()
        };
        c.algorithm = Algorithm::MveSac;
        c.mve.start_step = 401;
        assert_eq!(field(&c), "mve.start_step");
        c.mve.start_step = 400;
        c.validate().unwrap();
        // Plain SAC never expands: its `mve` is ignored.
        c.algorithm = Algorithm::Sac;
        c.mve.start_step = 5000;
        c.validate().unwrap();
    }

    #[test]
    fn bad_values_name_the_field() {
        let mut c = RlConfig::default();
        c.sac.tau = 0.0;
        assert!(c.validate().unwrap_err().to_string().contains("sac.tau"));
        let mut c = RlConfig::new(Algorithm::MveSac);
        c.model = Some(ModelConfig::dynode_euler());
        assert!(c.validate().unwrap_err().to_string().contains("model.kind"));
        assert!(Algorithm::parse("ppo").is_err());
        let c = RlConfig {
            updates_per_step: 0,
            ..RlConfig::default()
        };
        assert!(
            matches!(c.validate(), Err(RlError::Config { field, .. }) if field == "updates_per_step")
        );
        let mut c = RlConfig::new(Algorithm::DynodeSac);
        c.model_training.steps = 0;
        c.model_training.warmup_steps = 0;
        assert!(
            matches!(c.validate(), Err(RlError::Config { field, .. }) if field == "model_training.steps")
        );
        let mut c = RlConfig::new(Algorithm::DynodeSac);
        c.model = Some(ModelConfig {
            batch_size: 0,
            ..ModelConfig::dynode_rk4()
        });
        assert!(
            matches!(c.validate(), Err(RlError::Config { field, .. }) if field == "model.batch_size")
        );
        assert_eq!(
            Algorithm::parse("dynode_sac").unwrap(),
            Algorithm::DynodeSac
        );
    }
}
