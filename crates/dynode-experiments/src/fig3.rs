//! Figure 3 of the paper: the MountainCar phase space. A SAC agent is trained on
//! mountaincar-continuous (an agent run, resumable like any other), the NN baseline and DyNODE
//! are trained on random (as the paper: one random rollout of 1000 points) or policy
//! trajectories, and held-out trajectories of the policy are predicted open loop by each. `fig3.png` and `fig3.rrd` show the training-data
//! density, the true trajectory and the reconstructions in (position, velocity); `fig3.json`
//! and `fig3.md` hold the SAC return and each model's MPE on the held-out trajectories.

use std::fmt::Write as _;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use dynode_dynamics::{
    Dataset, EvalSet, ModelConfig, Rollout, build_model, constant_prediction, evaluate, score,
    train,
};
use dynode_rl::{ActionScale, Algorithm, RlConfig};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::agent::AgentOutcome;
use crate::config::agent::{AgentOutputConfig, AgentRunSpec};
use crate::config::{ConfigError, ConfigFile};
use crate::run::RunOptions;
use crate::rundir::write_atomic;

/// The task of Figure 3.
pub const TASK: &str = "mountaincar-continuous";

/// Trajectories: how many, from which seeds, of which policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyData {
    /// Episodes.
    pub episodes: usize,
    /// Seed of the episodes' initial states and of the policy's action noise.
    pub seed: u64,
    /// Sample actions from the stochastic policy (more varied data) instead of `tanh(mean)`.
    #[serde(default = "default_true")]
    pub stochastic: bool,
    /// Episodes of the uniform random policy instead of the SAC policy (the paper trains the
    /// models of Figure 3 on one random rollout of 1000 points: `episodes: 1, random: true`).
    #[serde(default)]
    pub random: bool,
}

fn default_true() -> bool {
    true
}

/// The Figure 3 experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fig3Config {
    /// A name for the experiment.
    pub name: String,
    /// The SAC agent on mountaincar-continuous (`algorithm` must be `sac`).
    pub agent: RlConfig,
    /// The agent run's checkpoints and metrics.
    #[serde(default)]
    pub agent_output: AgentOutputConfig,
    /// The models' training data: random or policy episodes.
    pub data: PolicyData,
    /// The held-out policy episodes (predicted open loop over the shortest one's length).
    pub eval: PolicyData,
    /// The models (distinct names), e.g. the NN baseline and DyNODE.
    pub models: Vec<ModelConfig>,
    /// Model seeds: for each seed `k` every model is trained (initialisation and batches seeded
    /// `seed + k`) on its own training data (seeded [`data_seed_of`]`(data.seed, k)`); the SAC
    /// policy and the held-out episodes are the same for all. Results are mean ± std over seeds; the figure shows the
    /// first seed's. Default `[0]`: one seed, as configs of earlier versions.
    #[serde(default = "first_seed")]
    pub seeds: Vec<u64>,
}

fn first_seed() -> Vec<u64> {
    vec![0]
}

/// The seed of model seed `k`'s training data: `data_seed` itself for `k = 0` (so one-seed
/// configs reproduce earlier versions' figure), decorrelated for the others.
pub fn data_seed_of(data_seed: u64, k: u64) -> u64 {
    data_seed ^ k.wrapping_mul(0x9e37_79b9_7f4a_7c15)
}

impl ConfigFile for Fig3Config {
    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |field: String, reason: String| Err(ConfigError::invalid(path, field, reason));
        crate::config::validate_name(&self.name, path)?;
        if self.agent.algorithm != Algorithm::Sac {
            return bad(
                "agent.algorithm".into(),
                format!(
                    "{}: Figure 3 uses a SAC policy",
                    self.agent.algorithm.name()
                ),
            );
        }
        self.agent
            .validate()
            .map_err(|e| ConfigError::from_library(path, e).within("agent"))?;
        // The agent-output rules are the agent config's.
        self.agent_output
            .check(path)
            .map_err(|e| e.within("agent_output"))?;
        for (name, d) in [("data", &self.data), ("eval", &self.eval)] {
            if d.episodes == 0 {
                return bad(format!("{name}.episodes"), "must be at least 1".into());
            }
            // Every episode can last the task's longest episode.
            let steps = dynode_envs::task_info(TASK).map_or(1000, |t| t.max_episode_steps);
            let transitions = d.episodes.saturating_mul(steps);
            if let Err(why) = crate::config::check_samples(transitions) {
                return bad(
                    format!("{name}.episodes"),
                    format!("{} episodes of up to {steps} steps: {why}", d.episodes),
                );
            }
        }
        if self.eval.random {
            return bad(
                "eval.random".into(),
                "the held-out episodes are the near-optimal policy's: must be false".into(),
            );
        }
        if self.seeds.is_empty() {
            return bad("seeds".into(), "need at least one seed".into());
        }
        if std::collections::BTreeSet::from_iter(&self.seeds).len() != self.seeds.len() {
            return bad("seeds".into(), "seeds must be distinct".into());
        }
        if let Some(k) = self
            .seeds
            .iter()
            .find(|&&k| data_seed_of(self.data.seed, k) == self.eval.seed)
        {
            return bad(
                "eval.seed".into(),
                format!(
                    "equals the seed of model seed {k}'s training data: keep the held-out \
                     episodes apart"
                ),
            );
        }
        crate::config::validate_models(&self.models, None, path)
    }
}

impl Fig3Config {
    /// The SAC agent run.
    pub fn agent_run(&self) -> AgentRunSpec {
        AgentRunSpec::new(
            &self.name,
            TASK,
            self.agent.clone(),
            self.agent_output.clone(),
        )
    }
}

/// One model's result on the held-out trajectories, over the seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fig3Model {
    /// Model name.
    pub model: String,
    /// MPE over the held-out trajectories, mean over seeds.
    pub mpe: f64,
    /// Its sample standard deviation over seeds (0 for one seed).
    #[serde(default)]
    pub mpe_std: f64,
    /// The MPE of each seed, in the config's order.
    #[serde(default)]
    pub mpe_per_seed: Vec<f64>,
    /// Normalised MPE, mean over seeds.
    pub normalized_mpe: f64,
    /// Training loss of the last iteration, mean over seeds.
    pub final_loss: f64,
    /// Training seconds of all seeds (differ between identical runs).
    pub train_seconds: f64,
}

/// What `fig3.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fig3Summary {
    /// The SAC agent's last evaluation return.
    pub sac_final_eval_return: Option<f64>,
    /// Its best evaluation return.
    pub sac_best_eval_return: Option<f64>,
    /// Its env steps.
    pub sac_steps: u64,
    /// Mean return of the training-data episodes.
    pub data_mean_return: f64,
    /// Whether the training data came from the uniform random policy.
    pub data_random: bool,
    /// Training transitions.
    pub data_transitions: usize,
    /// Mean return of the held-out episodes.
    pub eval_mean_return: f64,
    /// Steps predicted open loop (the shortest held-out episode); `horizon` in files of
    /// earlier versions.
    #[serde(alias = "horizon")]
    pub steps: usize,
    /// MPE of predicting "no change" (a reference point).
    pub no_change_mpe: f64,
    /// Each model's result.
    pub models: Vec<Fig3Model>,
}

/// What [`reproduce`] wrote.
#[derive(Debug, Clone)]
pub struct Fig3Files {
    /// `fig3.png`.
    pub plot: PathBuf,
    /// `fig3.rrd`.
    pub recording: PathBuf,
    /// `fig3.json`.
    pub summary: PathBuf,
    /// `fig3.md`.
    pub table: PathBuf,
}

/// `episodes` episodes of the policy of `trainer` (or of the uniform random policy, with
/// `d.random`) from seeds derived from `d.seed`.
fn policy_rollouts(trainer: &dynode_rl::Trainer, d: &PolicyData) -> Result<Vec<Rollout>> {
    let mut env = crate::tasks::make(TASK)?;
    if d.random {
        let max_len = env.max_episode_steps();
        let episodes = dynode_envs::random_rollouts(
            env.as_mut(),
            dynode_envs::Budget::Episodes(d.episodes),
            max_len,
            d.seed,
        )?;
        return Ok(episodes.iter().map(crate::data::to_rollout).collect());
    }
    let spec = env.action_spec().clone();
    let scale = ActionScale::new(&spec.low, &spec.high)?;
    let mut seeds = ChaCha8Rng::seed_from_u64(d.seed);
    let mut noise = ChaCha8Rng::seed_from_u64(d.seed ^ 0x9e37_79b9_7f4a_7c15);
    let ad = spec.dim();
    let (mut a, mut env_a) = (vec![0.0; ad], Vec::with_capacity(ad));
    let mut out = Vec::with_capacity(d.episodes);
    for _ in 0..d.episodes {
        let mut obs = env.reset(Some(seeds.next_u64())).to_vec();
        let mut r = Rollout {
            observations: obs.clone(),
            actions: Vec::new(),
            rewards: Vec::new(),
        };
        let max_steps = env.max_episode_steps();
        for t in 0..max_steps {
            trainer
                .agent()
                .act(&obs, !d.stochastic, &mut noise, &mut a)?;
            scale.to_env(&a, &mut env_a)?;
            let step = env.step(&env_a)?;
            r.actions.extend_from_slice(&env_a);
            r.rewards.push(step.reward);
            r.observations.extend_from_slice(step.obs);
            let done = step.terminated || step.truncated || t + 1 == max_steps;
            obs.clear();
            obs.extend_from_slice(step.obs);
            if done {
                break;
            }
        }
        out.push(r);
    }
    Ok(out)
}

/// (position, velocity) of every observation of a flat `[.., 2]` slice.
fn points(flat: &[f64]) -> Vec<(f64, f64)> {
    flat.chunks(2).map(|o| (o[0], o[1])).collect()
}

/// Sequence 0 of an eval-set-shaped prediction (`steps x [sequences, 2]`), from its start.
fn sequence0(set: &EvalSet, flat: &[f64]) -> Vec<(f64, f64)> {
    let o = set.obs_dim;
    std::iter::once((set.start[0], set.start[1]))
        .chain((0..set.steps).map(|k| {
            let at = k * set.sequences * o;
            (flat[at], flat[at + 1])
        }))
        .collect()
}

/// Runs Figure 3 of `config` under `out`: the SAC agent run in
/// `out/runs/mountaincar-continuous/sac/seed<seed>`, then the models, the plot, the recording
/// and the summary.
pub fn reproduce(config: &Fig3Config, out: &Path, progress: bool) -> Result<Fig3Files> {
    let spec = config.agent_run();
    let dir = out.join(spec.rel_dir());
    let t = Instant::now();
    let agent = match crate::agent::execute(&spec, &dir, &RunOptions::default())? {
        AgentOutcome::Finished(s) | AgentOutcome::Skipped(s) => s,
        AgentOutcome::Stopped(step) => bail!("the SAC run stopped at step {step}"),
    };
    if progress {
        crate::output::note(format_args!(
            "fig3: SAC {} steps, final eval return {} ({:.1} s)",
            agent.steps,
            agent
                .final_eval_return
                .map_or("none".to_string(), |r| format!("{r:.1}")),
            t.elapsed().as_secs_f64()
        ));
    }
    let trainer = crate::agent::load_trainer(&dir)?;
    let held_out = policy_rollouts(&trainer, &config.eval).context("collecting held-out data")?;
    let (od, ad) = (2, 1);
    let steps = held_out.iter().map(|r| r.rewards.len()).min().unwrap_or(0);
    if steps == 0 {
        bail!("the held-out policy episodes are empty");
    }
    let set =
        EvalSet::from_rollouts(&held_out, od, ad, steps).context("building the held-out set")?;
    let dt = crate::tasks::make(TASK)?.control_timestep();
    // Each seed's training data: the config's episodes, seeded per model seed.
    let mut datasets = Vec::with_capacity(config.seeds.len());
    for &k in &config.seeds {
        let d = PolicyData {
            seed: data_seed_of(config.data.seed, k),
            ..config.data.clone()
        };
        let train = policy_rollouts(&trainer, &d).context("collecting policy data")?;
        let mut data = Dataset::new(od, ad);
        for r in &train {
            data.push(r.clone()).context("building the dataset")?;
        }
        datasets.push((train, data));
    }
    let mut models = Vec::new();
    let mut lines = vec![("true".to_string(), sequence0(&set, &set.observations))];
    for m in &config.models {
        let mut per_seed = Vec::new();
        for (&k, (_, data)) in config.seeds.iter().zip(&datasets) {
            let t = Instant::now();
            let mut mk = m.clone();
            mk.seed = m.seed.wrapping_add(k);
            let mut model = build_model(&mk, od, ad, dt)?;
            model.fit_normalizer(data)?;
            let mut last = f64::NAN;
            train(model.as_mut(), data, mk.iterations, |_, step| {
                last = step.loss;
                ControlFlow::<()>::Continue(())
            })?;
            let train_seconds = t.elapsed().as_secs_f64();
            let rep = evaluate(model.as_ref(), &set).context("evaluating the model")?;
            if progress {
                crate::output::note(format_args!(
                    "fig3: {} seed {k} MPE {:.4} ({train_seconds:.1} s)",
                    m.name(),
                    rep.mpe
                ));
            }
            if per_seed.is_empty() {
                let pred = model.rollout(&set.start, &set.actions, set.sequences)?;
                lines.push((m.name().to_string(), sequence0(&set, &pred)));
            }
            per_seed.push((rep, last, train_seconds));
        }
        let mpes: Vec<f64> = per_seed.iter().map(|(r, _, _)| r.mpe).collect();
        let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / per_seed.len() as f64;
        models.push(Fig3Model {
            model: m.name().to_string(),
            mpe: mean(&mut mpes.iter().copied()),
            mpe_std: crate::stats::mean_std(&mpes).1,
            mpe_per_seed: mpes.clone(),
            normalized_mpe: mean(&mut per_seed.iter().map(|(r, _, _)| r.normalized_mpe)),
            final_loss: mean(&mut per_seed.iter().map(|(_, l, _)| *l)),
            train_seconds: per_seed.iter().map(|(_, _, t)| t).sum(),
        });
    }
    let (train, data) = &datasets[0];
    let mean_return = |rs: &[Rollout]| {
        rs.iter()
            .map(|r| r.rewards.iter().sum::<f64>())
            .sum::<f64>()
            / rs.len() as f64
    };
    let summary = Fig3Summary {
        sac_final_eval_return: agent.final_eval_return,
        sac_best_eval_return: agent.best_eval_return,
        sac_steps: agent.steps,
        data_mean_return: mean_return(train),
        data_random: config.data.random,
        data_transitions: data.transitions(),
        eval_mean_return: mean_return(&held_out),
        steps,
        no_change_mpe: score(&set, &constant_prediction(&set)).mpe,
        models,
    };
    let training: Vec<(f64, f64)> = train.iter().flat_map(|r| points(&r.observations)).collect();
    let seeds_note = match config.seeds.len() {
        1 => String::new(),
        n => format!(", seed {} of {n}", config.seeds[0]),
    };
    let plot = out.join("fig3.png");
    crate::plot::phase_space(
        &plot,
        &format!(
            "Fig. 3: MountainCar phase space (SAC return {:.1}, n={}{seeds_note})",
            summary.sac_final_eval_return.unwrap_or(f64::NAN),
            summary.data_transitions
        ),
        &training,
        &lines,
    )?;
    let recording = out.join("fig3.rrd");
    crate::record::write_phase_space_recording(&recording, &training, &lines)?;
    let json = out.join("fig3.json");
    write_atomic(&json, &serde_json::to_vec_pretty(&summary)?)?;
    let table = out.join("fig3.md");
    write_atomic(&table, markdown(&summary).as_bytes())?;
    Ok(Fig3Files {
        plot,
        recording,
        summary: json,
        table,
    })
}

fn markdown(s: &Fig3Summary) -> String {
    let ret = |r: Option<f64>| r.map_or("—".to_string(), |r| format!("{r:.2}"));
    let mut md = String::from("# Figure 3: MountainCar phase space\n\n");
    let _ = writeln!(
        md,
        "SAC policy: {} env steps, final evaluation return {} (best {}); the paper's \
         near-optimal policy scores about 93.\n\nModels trained on {} transitions of the {} policy \
         (mean episode return {:.2}); open-loop prediction of the held-out policy episodes \
         (mean return {:.2}) over {} steps.\n\n| model | MPE (mean ± std over seeds) | MPE per \
         seed | normalized MPE |\n|---|---|---|---|",
        s.sac_steps,
        ret(s.sac_final_eval_return),
        ret(s.sac_best_eval_return),
        s.data_transitions,
        if s.data_random {
            "uniform random"
        } else {
            "SAC"
        },
        s.data_mean_return,
        s.eval_mean_return,
        s.steps
    );
    for m in &s.models {
        let per_seed: Vec<String> = m.mpe_per_seed.iter().map(|v| format!("{v:.4}")).collect();
        let _ = writeln!(
            md,
            "| {} | {:.4} ± {:.4} (n={}) | {} | {:.4} |",
            m.model,
            m.mpe,
            m.mpe_std,
            m.mpe_per_seed.len(),
            per_seed.join(", "),
            m.normalized_mpe
        );
    }
    let _ = writeln!(md, "| no change | {:.4} | | |", s.no_change_mpe);
    md
}
