//! Replaying reference trajectories recorded from the peers (dm_control, gymnasium) and
//! measuring how far an [`Env`] deviates from them.
//!
//! The file format (the one of `tests/fixtures/*.json` in this crate, see [`fixtures_dir`], and in
//! dynode-mujoco, written by this crate's `tests/fixtures/record_reference.py`): a JSON object
//! with `source` (e.g. `"dm_control suite cartpole-swingup"`) and `trajectories`, each with
//! `seed`, the initial state (`qpos0`, `qvel0` for dm_control, plus per-task constants such as
//! the reacher `target`), `obs0`, the `actions` applied and after every step `obs`, `reward` and,
//! when recorded, `qpos`, `qvel`, `terminated`.
//!
//! The logic is generic over `&mut dyn Env` and a [`StateLayout`] that says how the env's physics
//! state is assembled from a record, so any crate implementing [`Env`] (e.g. a MuJoCo one) can
//! reuse it: [`replay_file`] with its own env and layout. [`replay_json`] does everything for the
//! tasks of this crate (task from `source`, layout, tolerance).

use std::collections::BTreeMap;
use std::fmt;

use serde::Deserialize;

use crate::env::{Env, EnvError};

/// Errors of reading or replaying a reference file.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// The JSON does not parse into the format.
    #[error("reference file: {0}")]
    Json(#[from] serde_json::Error),
    /// A field needed by the layout is missing or malformed.
    #[error("trajectory seed {seed}: field {field:?} missing or not a list of numbers")]
    Field {
        /// The trajectory's seed.
        seed: u64,
        /// The field name.
        field: String,
    },
    /// The lists of a trajectory disagree in length.
    #[error("trajectory seed {seed}: {what}")]
    Inconsistent {
        /// The trajectory's seed.
        seed: u64,
        /// What disagrees.
        what: String,
    },
    /// The file's `source` names no task of this crate.
    #[error("no dynode-envs task for reference source {0:?}")]
    UnknownSource(String),
    /// The env rejected a recorded state or action.
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// A parsed reference file.
#[derive(Debug, Clone, Deserialize)]
pub struct ReferenceFile {
    /// Where it was recorded, e.g. `"dm_control suite reacher-easy"`.
    #[serde(default)]
    pub source: String,
    /// Physics timestep of the peer, when recorded.
    #[serde(default)]
    pub physics_timestep: Option<f64>,
    /// Control timestep of the peer, when recorded.
    #[serde(default)]
    pub control_timestep: Option<f64>,
    /// The trajectories.
    pub trajectories: Vec<ReferenceTrajectory>,
}

/// One recorded trajectory.
#[derive(Debug, Clone, Deserialize)]
pub struct ReferenceTrajectory {
    /// The peer's seed.
    pub seed: u64,
    /// Initial generalised positions (dm_control).
    #[serde(default)]
    pub qpos0: Option<Vec<f64>>,
    /// Initial generalised velocities (dm_control).
    #[serde(default)]
    pub qvel0: Option<Vec<f64>>,
    /// Initial observation.
    pub obs0: Vec<f64>,
    /// The actions applied.
    pub actions: Vec<Vec<f64>>,
    /// Positions after each step (dm_control).
    #[serde(default)]
    pub qpos: Option<Vec<Vec<f64>>>,
    /// Velocities after each step (dm_control).
    #[serde(default)]
    pub qvel: Option<Vec<Vec<f64>>>,
    /// Observations after each step.
    pub obs: Vec<Vec<f64>>,
    /// Rewards of each step.
    pub reward: Vec<f64>,
    /// Terminated flags of each step (gymnasium); absent means never terminated.
    #[serde(default)]
    pub terminated: Option<Vec<bool>>,
    /// How the actions were drawn (e.g. `"push: uniform in [0.3, 1]"`).
    #[serde(default)]
    pub actions_kind: Option<String>,
    /// Any other field (e.g. the reacher `target` and `target_size`).
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

impl ReferenceTrajectory {
    /// A per-trajectory field holding a list of numbers, e.g. `"target"`.
    pub fn extra_numbers(&self, field: &str) -> Result<Vec<f64>, ReferenceError> {
        let bad = || ReferenceError::Field {
            seed: self.seed,
            field: field.to_string(),
        };
        let v = self.extra.get(field).ok_or_else(bad)?;
        match v {
            serde_json::Value::Array(a) => a.iter().map(|x| x.as_f64().ok_or_else(bad)).collect(),
            serde_json::Value::Number(n) => Ok(vec![n.as_f64().ok_or_else(bad)?]),
            _ => Err(bad()),
        }
    }
}

/// How an env's physics state is assembled from a record.
#[derive(Debug, Clone)]
pub enum StateLayout {
    /// `qpos ++ qvel ++ extra...`, the extras being per-trajectory constant fields (the reacher's
    /// `["target"]`). The state after step `t` is compared when `qpos`/`qvel` are recorded.
    QposQvel {
        /// Names of the constant fields appended to the state.
        extra: Vec<String>,
    },
    /// The observation is the whole state (gymnasium's mountain car). The initial state is
    /// `initial(seed)` when given (the observation may only be a rounding of it), else `obs0`.
    Observation {
        /// Recomputes the exact initial state from the peer's seed.
        initial: Option<fn(u64) -> Vec<f64>>,
    },
}

impl StateLayout {
    /// The physics state to start the replay from.
    pub fn initial_state(&self, traj: &ReferenceTrajectory) -> Result<Vec<f64>, ReferenceError> {
        match self {
            StateLayout::QposQvel { extra } => {
                let field = |f: &str| ReferenceError::Field {
                    seed: traj.seed,
                    field: f.into(),
                };
                let mut s = traj.qpos0.clone().ok_or_else(|| field("qpos0"))?;
                s.extend(traj.qvel0.as_ref().ok_or_else(|| field("qvel0"))?);
                for e in extra {
                    s.extend(traj.extra_numbers(e)?);
                }
                Ok(s)
            }
            StateLayout::Observation { initial: Some(f) } => Ok(f(traj.seed)),
            StateLayout::Observation { initial: None } => Ok(traj.obs0.clone()),
        }
    }

    /// The recorded physics state after step `t` (0-based), when the record has it.
    pub fn state_after(
        &self,
        traj: &ReferenceTrajectory,
        t: usize,
    ) -> Result<Option<Vec<f64>>, ReferenceError> {
        match self {
            StateLayout::QposQvel { extra } => match (&traj.qpos, &traj.qvel) {
                (Some(qp), Some(qv)) => {
                    let mut s = qp[t].clone();
                    s.extend(&qv[t]);
                    for e in extra {
                        s.extend(traj.extra_numbers(e)?);
                    }
                    Ok(Some(s))
                }
                _ => Ok(None),
            },
            StateLayout::Observation { .. } => Ok(Some(traj.obs[t].clone())),
        }
    }
}

/// Maximum absolute deviations allowed by a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// On the physics state.
    pub state: f64,
    /// On the observation.
    pub obs: f64,
    /// On the reward.
    pub reward: f64,
}

impl Tolerance {
    /// The acceptance tolerance of issue 4 for a task of this crate: 1e-6 over 200 steps for
    /// the dm_control tasks; for mountain car the float32 state must be reproduced exactly
    /// (deviation 0: identical to float32 precision, hence also the same terminated step).
    pub fn for_task(task: &str) -> Tolerance {
        if task == "mountaincar-continuous" {
            Tolerance {
                state: 0.0,
                obs: 0.0,
                reward: 0.0,
            }
        } else {
            Tolerance {
                state: 1e-6,
                obs: 1e-6,
                reward: 1e-6,
            }
        }
    }
}

/// The dynode-envs task a reference `source` was recorded from.
pub fn task_of_source(source: &str) -> Option<&'static str> {
    let s = source.to_ascii_lowercase();
    if s.contains("mountaincarcontinuous") {
        return Some("mountaincar-continuous");
    }
    crate::TASKS.iter().copied().find(|t| s.contains(t))
}

/// The state layout of a task of this crate.
pub fn layout_for(task: &str) -> Option<StateLayout> {
    match task {
        "cartpole-swingup" | "cartpole-balance" => Some(StateLayout::QposQvel { extra: vec![] }),
        "reacher-easy" | "reacher-hard" => Some(StateLayout::QposQvel {
            extra: vec!["target".to_string()],
        }),
        "mountaincar-continuous" => Some(StateLayout::Observation {
            initial: Some(|seed| crate::mountaincar::gymnasium_initial_state(seed).to_vec()),
        }),
        _ => None,
    }
}

/// The deviations of one replayed trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryReport {
    /// The trajectory's seed.
    pub seed: u64,
    /// How its actions were drawn, when recorded.
    pub actions_kind: Option<String>,
    /// Steps replayed.
    pub steps: usize,
    /// Max abs deviation of the physics state over all steps (NaN counts as infinite).
    pub state: f64,
    /// Max abs deviation of the observation, `obs0` included.
    pub obs: f64,
    /// Max abs deviation of the reward.
    pub reward: f64,
    /// Steps whose terminated flag differs from the record.
    pub terminated_mismatches: usize,
    /// First step (1-based) the record says terminated.
    pub terminated_step_ref: Option<usize>,
    /// First step (1-based) the env said terminated.
    pub terminated_step_env: Option<usize>,
}

impl TrajectoryReport {
    /// Whether every deviation is within `tol` and the terminated flags all agree.
    pub fn within(&self, tol: &Tolerance) -> bool {
        self.state <= tol.state
            && self.obs <= tol.obs
            && self.reward <= tol.reward
            && self.terminated_mismatches == 0
    }
}

/// The deviations of every trajectory of a file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileReport {
    /// The env's task name.
    pub task: String,
    /// The file's `source`.
    pub source: String,
    /// The tolerance the report is judged against.
    pub tolerance: Tolerance,
    /// One report per trajectory.
    pub trajectories: Vec<TrajectoryReport>,
}

impl FileReport {
    /// Whether every trajectory is within the tolerance.
    pub fn passed(&self) -> bool {
        self.trajectories.iter().all(|t| t.within(&self.tolerance))
    }
    /// Max state deviation over all trajectories.
    pub fn max_state(&self) -> f64 {
        self.trajectories
            .iter()
            .map(|t| t.state)
            .fold(0.0, f64::max)
    }
    /// Max observation deviation over all trajectories.
    pub fn max_obs(&self) -> f64 {
        self.trajectories.iter().map(|t| t.obs).fold(0.0, f64::max)
    }
    /// Max reward deviation over all trajectories.
    pub fn max_reward(&self) -> f64 {
        self.trajectories
            .iter()
            .map(|t| t.reward)
            .fold(0.0, f64::max)
    }
}

impl fmt::Display for FileReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let tol = &self.tolerance;
        writeln!(
            f,
            "{} ({}): tolerance state {:.0e}, obs {:.0e}, reward {:.0e}",
            self.task, self.source, tol.state, tol.obs, tol.reward
        )?;
        for t in &self.trajectories {
            let term = match (t.terminated_step_ref, t.terminated_step_env) {
                (None, None) => String::new(),
                (r, e) => format!(" terminated ref {r:?} env {e:?}"),
            };
            writeln!(
                f,
                "  seed {:>3} {:<28} steps {:>4}  state {:.3e}  obs {:.3e}  reward {:.3e}{}{}  {}",
                t.seed,
                t.actions_kind.as_deref().unwrap_or("-"),
                t.steps,
                t.state,
                t.obs,
                t.reward,
                term,
                if t.terminated_mismatches > 0 {
                    format!(" ({} terminated mismatches)", t.terminated_mismatches)
                } else {
                    String::new()
                },
                if t.within(tol) { "ok" } else { "FAIL" }
            )?;
        }
        write!(
            f,
            "  max: state {:.3e}  obs {:.3e}  reward {:.3e}  {}",
            self.max_state(),
            self.max_obs(),
            self.max_reward(),
            if self.passed() { "PASS" } else { "FAIL" }
        )
    }
}

/// Max abs difference; NaN or a length mismatch counts as infinite.
fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    if a.len() != b.len() {
        return f64::INFINITY;
    }
    a.iter().zip(b).fold(0.0, |m, (x, y)| {
        let d = (x - y).abs();
        if d.is_nan() { f64::INFINITY } else { m.max(d) }
    })
}

/// Replays one trajectory: resets `env` (to clear its step count), sets the recorded initial
/// state, applies the recorded actions and compares state, observation, reward and terminated
/// flag at every step.
pub fn replay_trajectory(
    env: &mut dyn Env,
    layout: &StateLayout,
    traj: &ReferenceTrajectory,
) -> Result<TrajectoryReport, ReferenceError> {
    let n = traj.actions.len();
    let inconsistent = |what: &str| ReferenceError::Inconsistent {
        seed: traj.seed,
        what: what.into(),
    };
    if traj.obs.len() != n || traj.reward.len() != n {
        return Err(inconsistent("actions, obs and reward differ in length"));
    }
    if traj.terminated.as_ref().is_some_and(|t| t.len() != n)
        || traj.qpos.as_ref().is_some_and(|q| q.len() != n)
        || traj.qvel.as_ref().is_some_and(|q| q.len() != n)
    {
        return Err(inconsistent(
            "terminated / qpos / qvel and actions differ in length",
        ));
    }
    env.reset(Some(traj.seed));
    env.set_state(&layout.initial_state(traj)?)?;
    let mut rep = TrajectoryReport {
        seed: traj.seed,
        actions_kind: traj.actions_kind.clone(),
        steps: n,
        state: 0.0,
        obs: max_abs_diff(env.observation(), &traj.obs0),
        reward: 0.0,
        terminated_mismatches: 0,
        terminated_step_ref: None,
        terminated_step_env: None,
    };
    for t in 0..n {
        let out = env.step(&traj.actions[t])?;
        rep.obs = rep.obs.max(max_abs_diff(out.obs, &traj.obs[t]));
        let dr = (out.reward - traj.reward[t]).abs();
        rep.reward = rep.reward.max(if dr.is_nan() { f64::INFINITY } else { dr });
        let term_ref = traj.terminated.as_ref().is_some_and(|v| v[t]);
        let term_env = out.terminated;
        if term_ref != term_env {
            rep.terminated_mismatches += 1;
        }
        if term_ref && rep.terminated_step_ref.is_none() {
            rep.terminated_step_ref = Some(t + 1);
        }
        if term_env && rep.terminated_step_env.is_none() {
            rep.terminated_step_env = Some(t + 1);
        }
        if let Some(s) = layout.state_after(traj, t)? {
            rep.state = rep.state.max(max_abs_diff(env.state(), &s));
        }
    }
    Ok(rep)
}

/// Replays every trajectory of `file` on `env`.
pub fn replay_file(
    env: &mut dyn Env,
    layout: &StateLayout,
    file: &ReferenceFile,
    tolerance: Tolerance,
) -> Result<FileReport, ReferenceError> {
    let trajectories = file
        .trajectories
        .iter()
        .map(|t| replay_trajectory(env, layout, t))
        .collect::<Result<_, _>>()?;
    Ok(FileReport {
        task: env.name().to_string(),
        source: file.source.clone(),
        tolerance,
        trajectories,
    })
}

/// Parses a reference file of one of this crate's tasks and replays it with the task's env,
/// layout and acceptance tolerance.
pub fn replay_json(json: &str) -> Result<FileReport, ReferenceError> {
    let file: ReferenceFile = serde_json::from_str(json)?;
    let task = task_of_source(&file.source)
        .ok_or_else(|| ReferenceError::UnknownSource(file.source.clone()))?;
    let mut env = crate::make(task)?;
    let layout = layout_for(task).expect("every task has a layout");
    replay_file(env.as_mut(), &layout, &file, Tolerance::for_task(task))
}

/// This crate's reference recordings: the folder `tests/fixtures/` of its source (part of the
/// published package), with dm_control's cartpole and reacher and gymnasium's mountain car files
/// that its acceptance tests (`tests/reference.rs`) replay, and `record_reference.py`, which
/// regenerates them. For other crates' tests too (dynode-mujoco checks that its replay rejects
/// them); the path is the one this crate was built from.
pub fn fixtures_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// The command-line driver shared by the `replay` examples (this crate's and dynode-mujoco's):
/// takes the file paths from the command line, replays each file's JSON with `replay`, prints
/// the path and the report (errors to stderr). Exit code: 0 when every file was read, replayed
/// and passed, 1 otherwise, 2 (with a usage line) without files.
pub fn replay_cli<E: std::fmt::Display>(
    mut replay: impl FnMut(&str) -> Result<FileReport, E>,
) -> std::process::ExitCode {
    let paths: Vec<String> = std::env::args().skip(1).collect();
    if paths.is_empty() {
        eprintln!("usage: replay FILE...   (reference trajectory JSON files)");
        return std::process::ExitCode::from(2);
    }
    let mut ok = true;
    for path in &paths {
        let report = std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|json| replay(&json).map_err(|e| e.to_string()));
        match report {
            Ok(r) => {
                println!("{path}\n{r}");
                ok &= r.passed();
            }
            Err(e) => {
                eprintln!("{path}: {e}");
                ok = false;
            }
        }
    }
    if ok {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::FAILURE
    }
}
