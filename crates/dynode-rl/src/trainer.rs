//! The whole loop, top to bottom (like CleanRL's `sac_continuous_action.py`): act (random for
//! the first steps, then the stochastic policy), step the env, store the transition, reset at
//! episode end; once learning starts, train the dynamics model on its schedule and do
//! `updates_per_step` SAC updates (with value expansion once the model is warm); evaluate
//! deterministically every `eval.every` steps. Checkpoint and resume at any step.

use std::fmt;
use std::sync::Mutex;
use std::time::Instant;

use dynode_autodiff::ParallelPlan;
use dynode_dynamics::{DynamicsModel, build_model};
use dynode_envs::Env;
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::{
    CHECKPOINT_FORMAT, CHECKPOINT_VERSION, Checkpoint, EpisodeState, EvalRecord, RngStreams,
};
use crate::config::{RlConfig, TwinPolicy};
use crate::error::{Result, RlError};
use crate::metrics::MetricsSink;
use crate::replay::{ActionScale, Batch, ReplayBuffer, Transition};
use crate::sac::{CriticTargets, Sac, UpdateStats};
use crate::value_expansion::{ExpansionBuffers, ImaginedWorld, expand};

/// What a finished [`Trainer::train`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentResult {
    /// Environment steps done.
    pub steps: u64,
    /// Finished training episodes.
    pub episodes: u64,
    /// Every evaluation, in order (the last one at the final step).
    pub evals: Vec<EvalRecord>,
}

impl AgentResult {
    /// Mean return of the last evaluation.
    pub fn final_eval_return(&self) -> Option<f64> {
        self.evals.last().map(EvalRecord::mean)
    }
}

/// How a run uses its threads, decided on the machine when it starts (results never depend
/// on it: products split over output blocks, the twin predicts whole rows).
#[derive(Clone, Debug, PartialEq)]
pub struct ThreadPlan {
    /// Threads the config allows (`matmul_threads`).
    pub threads: usize,
    /// Which matrix products split over them (`None` with one thread).
    pub products: Option<ParallelPlan>,
    /// Whether a twin of the model predicts half of every imagined batch on a second thread.
    pub twin: bool,
    /// Seconds to predict one imagined batch alone and split with the twin, when
    /// [`TwinPolicy::Measure`] timed it.
    pub twin_secs: Option<(f64, f64)>,
}

impl fmt::Display for ThreadPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(products) = &self.products else {
            return write!(f, "one thread");
        };
        write!(f, "{}; ", products.summary())?;
        let twin = if self.twin { "on" } else { "off" };
        match self.twin_secs {
            Some((alone, split)) => write!(
                f,
                "imagined batches on two threads: {twin} ({:.2}x measured)",
                alone / split
            ),
            None => write!(f, "imagined batches on two threads: {twin}"),
        }
    }
}

/// How much faster an imagined batch must be predicted with the twin for the twin to be kept.
const MIN_TWIN_GAIN: f64 = 1.1;

/// Runs SAC, MVE-SAC or DyNODE-SAC on one environment.
pub struct Trainer {
    config: RlConfig,
    env: Box<dyn Env>,
    eval_env: Box<dyn Env>,
    /// A copy used only for its pure reward and terminal functions in imagination.
    reward_env: Box<dyn Env>,
    scale: ActionScale,
    sac: Sac,
    replay: ReplayBuffer,
    model: Option<Box<dyn DynamicsModel>>,
    /// With `matmul_threads >= 2`: a copy of the model, synchronised after every change, that
    /// predicts half of each imagined batch on a second thread ([`ImaginedWorld::twin`]).
    twin: Option<Mutex<Box<dyn DynamicsModel>>>,
    threads: ThreadPlan,
    model_ready: bool,
    rngs: RngStreams,
    step: u64,
    episodes_done: u64,
    episode: EpisodeState,
    evals: Vec<EvalRecord>,
    batch: Batch,
    targets: CriticTargets,
    actor_obs: Vec<f32>,
    expansion: ExpansionBuffers,
    policy_action: Vec<f64>,
    env_action: Vec<f64>,
    next_obs: Vec<f64>,
}

/// First stream id of the held initial actions (one stream per block; the run's own streams
/// are 1-5).
const HELD_ACTION_STREAMS: u64 = 1 << 40;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

impl Trainer {
    /// A new run of `config` on `env` (any [`Env`], e.g. `dynode_envs::make(name)?` or a MuJoCo
    /// env). Validates the config and that the env's actions are bounded; resets the env for
    /// the first episode.
    pub fn new(config: RlConfig, mut env: Box<dyn Env>) -> Result<Self> {
        config.validate()?;
        config.check_reward_range(env.reward_range())?;
        let (od, ad) = (env.observation_spec().dim(), env.action_spec().dim());
        let spec = env.action_spec();
        let scale = ActionScale::new(&spec.low, &spec.high).map_err(|e| RlError::EnvMismatch {
            env: env.name().to_string(),
            why: e.to_string(),
        })?;
        let sac = Sac::new(od, ad, &config.sac, config.seed)?;
        let model = match config.model_config() {
            None => None,
            Some(m) => Some(build_model(&m, od, ad, env.control_timestep())?),
        };
        sac.tape().set_matmul_threads(config.matmul_threads);
        let twin = match (&model, config.model_config()) {
            (Some(_), Some(m))
                if config.matmul_threads >= 2 && config.twin != TwinPolicy::Never =>
            {
                let twin = build_model(&m, od, ad, env.control_timestep())?;
                twin.set_matmul_threads(1);
                Some(Mutex::new(twin))
            }
            _ => None,
        };
        if let Some(m) = &model {
            m.set_matmul_threads(prediction_threads(&config, twin.is_some()));
        }
        let mut rngs = RngStreams {
            explore: stream(config.seed, 1),
            batch: stream(config.seed, 2),
            episodes: stream(config.seed, 4),
            model: stream(config.seed, 5),
        };
        let seed = rngs.episodes.next_u64();
        let obs = env.reset(Some(seed)).to_vec();
        let eval_env = env.box_clone();
        let reward_env = env.box_clone();
        let threads = ThreadPlan {
            threads: config.matmul_threads,
            products: (config.matmul_threads >= 2)
                .then(|| ParallelPlan::for_threads(config.matmul_threads)),
            twin: twin.is_some(),
            twin_secs: None,
        };
        let mut trainer = Trainer {
            replay: ReplayBuffer::new(config.replay_capacity, od, ad),
            config,
            env,
            eval_env,
            reward_env,
            scale,
            sac,
            model,
            twin,
            threads,
            model_ready: false,
            rngs,
            step: 0,
            episodes_done: 0,
            episode: EpisodeState {
                id: 0,
                seed,
                steps: 0,
                ret: 0.0,
                obs,
                physics: Vec::new(),
                solver: Vec::new(),
            },
            evals: Vec::new(),
            batch: Batch::default(),
            targets: CriticTargets::default(),
            actor_obs: Vec::new(),
            expansion: ExpansionBuffers::default(),
            policy_action: vec![0.0; ad],
            env_action: Vec::with_capacity(ad),
            next_obs: Vec::with_capacity(od),
        };
        trainer.decide_twin()?;
        Ok(trainer)
    }

    /// Keeps or drops the twin as the config's [`TwinPolicy`] says (timing it for `Measure`).
    fn decide_twin(&mut self) -> Result<()> {
        if self.twin.is_none() {
            return Ok(());
        }
        match self.config.twin {
            // `Never` built no twin.
            TwinPolicy::Always | TwinPolicy::Never => {}
            TwinPolicy::Measure => {
                let (alone, split) = self.time_twin()?;
                self.threads.twin_secs = Some((alone, split));
                if alone < MIN_TWIN_GAIN * split {
                    self.twin = None;
                }
            }
        }
        self.threads.twin = self.twin.is_some();
        if let Some(m) = &self.model {
            m.set_matmul_threads(prediction_threads(&self.config, self.twin.is_some()));
        }
        Ok(())
    }

    /// Seconds to predict one imagined batch (the SAC batch) alone, with the products split
    /// as the machine's plan says, and split by rows with the twin; best of 5 rounds.
    fn time_twin(&self) -> Result<(f64, f64)> {
        let (Some(model), Some(twin)) = (self.model.as_deref(), self.twin.as_ref()) else {
            return Ok((0.0, 0.0));
        };
        let rows = self.config.sac.batch_size;
        let obs = vec![0.0; rows * model.obs_dim()];
        let actions = vec![0.0; rows * model.act_dim()];
        let alone = ImaginedWorld {
            model,
            twin: None,
            env: self.reward_env.as_ref(),
            scale: &self.scale,
        };
        let split = ImaginedWorld {
            twin: Some(twin),
            ..alone
        };
        let time = |world: &ImaginedWorld, threads: usize| -> Result<f64> {
            model.set_matmul_threads(threads);
            let start = Instant::now();
            for _ in 0..3 {
                std::hint::black_box(world.predict(&obs, &actions, rows)?);
            }
            Ok(start.elapsed().as_secs_f64() / 3.0)
        };
        let (mut best_alone, mut best_split) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..5 {
            best_alone = best_alone.min(time(&alone, self.config.matmul_threads)?);
            best_split = best_split.min(time(&split, 1)?);
        }
        Ok((best_alone, best_split))
    }

    /// How this run uses its threads (decided when it started).
    pub fn thread_plan(&self) -> &ThreadPlan {
        &self.threads
    }

    /// The config.
    pub fn config(&self) -> &RlConfig {
        &self.config
    }

    /// Environment steps done.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The SAC agent.
    pub fn agent(&self) -> &Sac {
        &self.sac
    }

    /// The dynamics model (`mve-sac`, `dynode-sac`).
    pub fn model(&self) -> Option<&dyn DynamicsModel> {
        self.model.as_deref()
    }

    /// The replay buffer.
    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// Evaluations so far.
    pub fn evals(&self) -> &[EvalRecord] {
        &self.evals
    }

    /// Runs `config.total_steps` environment steps (from wherever the run is), then evaluates
    /// once more unless an evaluation just ran (and `eval.episodes > 0`).
    pub fn train(&mut self, sink: &mut dyn MetricsSink) -> Result<AgentResult> {
        self.run_until(self.config.total_steps, sink)?;
        let evaluated_now = self.evals.last().is_some_and(|e| e.step == self.step);
        if !evaluated_now && self.config.eval.episodes > 0 {
            self.evaluate_and_record(sink)?;
        }
        Ok(AgentResult {
            steps: self.step,
            episodes: self.episodes_done,
            evals: self.evals.clone(),
        })
    }

    /// Steps until `step_count() == steps` (no final evaluation).
    pub fn run_until(&mut self, steps: u64, sink: &mut dyn MetricsSink) -> Result<()> {
        while self.step < steps {
            self.step_once(sink)?;
        }
        Ok(())
    }

    /// One environment step and the learning it triggers.
    pub fn step_once(&mut self, sink: &mut dyn MetricsSink) -> Result<()> {
        // Act.
        let repeat = self.config.initial_action_repeat;
        if self.step < self.config.initial_random_steps && repeat <= 1 {
            for a in self.policy_action.iter_mut() {
                *a = self.rngs.explore.random_range(-1.0..1.0);
            }
        } else if self.step < self.config.initial_random_steps {
            // Held for `repeat` steps: drawn from a stream keyed by the block, so a resumed
            // run draws the same action without storing it.
            let mut rng = stream(self.config.seed, HELD_ACTION_STREAMS + self.step / repeat);
            for a in self.policy_action.iter_mut() {
                *a = rng.random_range(-1.0..1.0);
            }
        } else {
            self.sac.act(
                &self.episode.obs,
                false,
                &mut self.rngs.explore,
                &mut self.policy_action,
            )?;
        }
        self.scale
            .to_env(&self.policy_action, &mut self.env_action)?;
        let max_steps = self.env.max_episode_steps() as u64;
        let out = self.env.step(&self.env_action)?;
        let (reward, terminated, env_truncated) = (out.reward, out.terminated, out.truncated);
        self.next_obs.clear();
        self.next_obs.extend_from_slice(out.obs);
        let next = &self.next_obs;
        if let Some(i) = next.iter().position(|v| !v.is_finite()) {
            return Err(RlError::NonFiniteEnv {
                what: "observation",
                step: self.step,
                index: i,
                value: next[i],
            });
        }
        if !reward.is_finite() {
            return Err(RlError::NonFiniteEnv {
                what: "reward",
                step: self.step,
                index: 0,
                value: reward,
            });
        }
        let ep = &mut self.episode;
        ep.steps += 1;
        // The time limit is counted here too, so a restored episode ends where it would have.
        let truncated = env_truncated || ep.steps >= max_steps;
        self.replay.push(&Transition {
            obs: &ep.obs,
            action: &self.policy_action,
            reward,
            next_obs: next,
            terminated,
            truncated,
            episode: ep.id,
            step: ep.steps - 1,
        })?;
        ep.obs.clear();
        ep.obs.extend_from_slice(next);
        ep.ret += reward;
        self.step += 1;
        if terminated || truncated {
            sink.record(self.step, "episode/return", ep.ret);
            sink.record(self.step, "episode/length", ep.steps as f64);
            self.episodes_done += 1;
            let seed = self.rngs.episodes.next_u64();
            let obs = self.env.reset(Some(seed));
            self.episode = EpisodeState {
                id: self.episode.id + 1,
                seed,
                steps: 0,
                ret: 0.0,
                obs: obs.to_vec(),
                physics: Vec::new(),
                solver: Vec::new(),
            };
        }

        // Learn.
        if self.step >= self.config.learning_starts {
            self.train_model(sink)?;
            for _ in 0..self.config.updates_per_step {
                let stats = self.update()?;
                if (self.sac.updates() - 1).is_multiple_of(self.config.log_every) {
                    record_update(sink, self.step, &stats);
                }
            }
        }

        // Evaluate.
        let every = self.config.eval.every;
        if every > 0 && self.step.is_multiple_of(every) {
            self.evaluate_and_record(sink)?;
        }
        Ok(())
    }

    /// The model's training on its schedule: the normaliser fit and warm-up when learning
    /// starts, then `steps` gradient steps every `every` environment steps.
    fn train_model(&mut self, sink: &mut dyn MetricsSink) -> Result<()> {
        let Some(model) = self.model.as_mut() else {
            return Ok(());
        };
        let schedule = &self.config.model_training;
        let steps = if !self.model_ready {
            model.fit_normalizer(&self.replay.to_dataset(&self.scale)?)?;
            self.model_ready = true;
            schedule.warmup_steps
        } else if self.step.is_multiple_of(schedule.every) {
            schedule.steps
        } else {
            return Ok(());
        };
        if steps == 0 {
            return self.sync_twin();
        }
        let Some(model) = self.model.as_mut() else {
            return Ok(());
        };
        let (batch, horizon) = (model.config().batch_size, model.config().window());
        let (mut loss, mut reward_loss) = (0.0, None::<f64>);
        // Training splits its products over the threads; prediction splits rows (the twin).
        model.set_matmul_threads(self.config.matmul_threads);
        for _ in 0..steps {
            let w =
                self.replay
                    .sample_windows(batch, horizon, &self.scale, &mut self.rngs.model)?;
            let m = model.train_on_batch(&w)?;
            loss += m.loss;
            if let Some(r) = m.reward_loss {
                *reward_loss.get_or_insert(0.0) += r;
            }
        }
        model.set_matmul_threads(prediction_threads(&self.config, self.twin.is_some()));
        self.sync_twin()?;
        sink.record(self.step, "model/loss", loss / steps as f64);
        if let Some(r) = reward_loss {
            sink.record(self.step, "model/reward_loss", r / steps as f64);
        }
        Ok(())
    }

    /// Copies the model into its twin (parameters, normaliser, everything a checkpoint holds).
    fn sync_twin(&mut self) -> Result<()> {
        if let (Some(model), Some(twin)) = (&self.model, &mut self.twin) {
            let twin = twin.get_mut().unwrap_or_else(|e| e.into_inner());
            twin.restore(&model.checkpoint())?;
        }
        Ok(())
    }

    /// One SAC update, with value-expansion targets once the model is warm.
    fn update(&mut self) -> Result<UpdateStats> {
        let b = self.config.sac.batch_size;
        self.replay
            .sample(b, &mut self.rngs.batch, &mut self.batch)?;
        let mve = self.model_ready && self.step >= self.config.mve.start_step;
        match self.model.as_deref() {
            Some(model) if mve => {
                let world = ImaginedWorld {
                    model,
                    twin: self.twin.as_ref(),
                    env: self.reward_env.as_ref(),
                    scale: &self.scale,
                };
                expand(
                    &mut self.sac,
                    &world,
                    &self.config.mve,
                    &self.batch,
                    &mut self.expansion,
                    &mut self.targets,
                )?;
                self.actor_obs.clear();
                self.actor_obs
                    .extend(self.batch.obs.iter().map(|&v| v as f32));
                self.sac
                    .update_with_targets(&self.targets, &self.actor_obs, b)
            }
            _ => self.sac.update(&self.batch),
        }
    }

    /// Deterministic evaluation: `episodes` episodes of `tanh(mean)` actions from the same
    /// initial states every time (seeded by `eval.seed`); returns their returns. Uses its
    /// own copy of the env, so the training episode is undisturbed.
    pub fn evaluate(&mut self, episodes: usize) -> Result<Vec<f64>> {
        let mut seeds = ChaCha8Rng::seed_from_u64(self.config.eval.seed);
        let ad = self.scale.dim();
        let (mut a, mut env_a) = (vec![0.0; ad], Vec::with_capacity(ad));
        let mut dummy = ChaCha8Rng::seed_from_u64(0);
        let max_steps = self.eval_env.max_episode_steps();
        let mut returns = Vec::with_capacity(episodes);
        for _ in 0..episodes {
            let mut obs = self.eval_env.reset(Some(seeds.next_u64())).to_vec();
            let mut ret = 0.0;
            for t in 0..max_steps {
                self.sac.act(&obs, true, &mut dummy, &mut a)?;
                self.scale.to_env(&a, &mut env_a)?;
                let out = self.eval_env.step(&env_a)?;
                ret += out.reward;
                obs.clear();
                obs.extend_from_slice(out.obs);
                if out.terminated || out.truncated || t + 1 == max_steps {
                    break;
                }
            }
            if !ret.is_finite() {
                return Err(RlError::NonFiniteEnv {
                    what: "reward",
                    step: self.step,
                    index: 0,
                    value: ret,
                });
            }
            returns.push(ret);
        }
        Ok(returns)
    }

    fn evaluate_and_record(&mut self, sink: &mut dyn MetricsSink) -> Result<()> {
        let returns = self.evaluate(self.config.eval.episodes)?;
        let rec = EvalRecord {
            step: self.step,
            returns,
        };
        let mean = rec.mean();
        let n = rec.returns.len() as f64;
        let var = rec.returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
        sink.record(self.step, "eval/return", mean);
        sink.record(self.step, "eval/return_std", var.sqrt());
        let min = rec.returns.iter().copied().fold(f64::INFINITY, f64::min);
        let max = rec
            .returns
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        sink.record(self.step, "eval/return_min", min);
        sink.record(self.step, "eval/return_max", max);
        self.evals.push(rec);
        Ok(())
    }

    /// Everything needed to resume this run exactly.
    pub fn checkpoint(&self) -> Checkpoint {
        let mut episode = self.episode.clone();
        episode.physics = self.env.state().to_vec();
        episode.solver = self.env.solver_state().to_vec();
        Checkpoint {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            config: self.config.clone(),
            env_name: self.env.name().to_string(),
            step: self.step,
            episodes_done: self.episodes_done,
            sac: self.sac.state(),
            replay: self.replay.clone(),
            model: self.model.as_ref().map(|m| m.checkpoint()),
            model_ready: self.model_ready,
            rngs: self.rngs.clone(),
            episode,
            evals: self.evals.clone(),
        }
    }

    /// Resumes a run from a checkpoint, on a fresh env of the same task. The env is reset
    /// with the episode's seed and set to the saved physics state and solver warm start; an
    /// error if that does not reproduce the saved observation bit for bit (an env with hidden
    /// state). A checkpoint whose values are impossible ([`Checkpoint::validate`]) is
    /// [`RlError::CorruptCheckpoint`], before anything is built.
    pub fn from_checkpoint(ckpt: &Checkpoint, env: Box<dyn Env>) -> Result<Self> {
        if ckpt.format != CHECKPOINT_FORMAT || ckpt.version != CHECKPOINT_VERSION {
            return Err(RlError::Checkpoint(format!(
                "format `{}` version {}, this build reads `{CHECKPOINT_FORMAT}` version \
                 {CHECKPOINT_VERSION}",
                ckpt.format, ckpt.version
            )));
        }
        if env.name() != ckpt.env_name {
            return Err(RlError::Checkpoint(format!(
                "checkpoint of a run on `{}`, env given is `{}`",
                ckpt.env_name,
                env.name()
            )));
        }
        ckpt.validate()?;
        let mut t = Trainer::new(ckpt.config.clone(), env)?;
        if ckpt.replay.obs_dim() != t.replay.obs_dim()
            || ckpt.replay.act_dim() != t.replay.act_dim()
            || ckpt.replay.capacity() != t.replay.capacity()
        {
            return Err(RlError::Checkpoint("replay buffer sizes differ".into()));
        }
        ckpt.replay.check()?;
        match (t.model.as_mut(), &ckpt.model) {
            (Some(m), Some(c)) => {
                // Refused now rather than at the next model round, steps later.
                c.check_training_rules()?;
                m.restore(c)?;
                t.sync_twin()?;
            }
            (None, None) => {}
            _ => {
                return Err(RlError::Checkpoint(
                    "model present in only one of run and checkpoint".into(),
                ));
            }
        }
        t.sac.load_state(&ckpt.sac)?;
        t.env.reset(Some(ckpt.episode.seed));
        t.env.set_state(&ckpt.episode.physics)?;
        if !ckpt.episode.solver.is_empty() {
            t.env.set_solver_state(&ckpt.episode.solver)?;
        }
        if t.env.observation() != &ckpt.episode.obs[..] {
            return Err(RlError::Checkpoint(
                "the env's physics state does not reproduce the saved observation".into(),
            ));
        }
        t.replay = ckpt.replay.clone();
        t.model_ready = ckpt.model_ready;
        t.rngs = ckpt.rngs.clone();
        t.step = ckpt.step;
        t.episodes_done = ckpt.episodes_done;
        t.episode = ckpt.episode.clone();
        t.episode.physics.clear();
        t.episode.solver.clear();
        t.evals = ckpt.evals.clone();
        Ok(t)
    }
}

/// Threads of the model's own products when it predicts: 1 when a twin takes the second
/// thread, else the config's.
fn prediction_threads(config: &RlConfig, twin: bool) -> usize {
    if twin { 1 } else { config.matmul_threads }
}

fn record_update(sink: &mut dyn MetricsSink, step: u64, s: &UpdateStats) {
    sink.record(step, "train/critic_loss", s.critic_loss);
    sink.record(step, "train/q", s.q_mean);
    sink.record(step, "train/target", s.target_mean);
    if let Some(a) = &s.actor {
        sink.record(step, "train/actor_loss", a.actor_loss);
        sink.record(step, "train/alpha", a.alpha);
        sink.record(step, "train/alpha_loss", a.alpha_loss);
        sink.record(step, "train/entropy", a.entropy);
    }
}
