//! The [`Env`] trait (gymnasium / dm_env style), its specs, step outcome and errors.

use crate::check;
use crate::draw::Drawing;

/// Errors of the environments. Every fallible call that returns one leaves the env unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// The action does not have the action spec's length.
    #[error("action has length {got}, expected {expected}")]
    ActionLength {
        /// Length of the action spec.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// An action component is NaN or infinite.
    #[error("action[{index}] is not finite ({value})")]
    NonFiniteAction {
        /// Index of the first non-finite component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A physics state does not have the env's state length.
    #[error("physics state has length {got}, expected {expected}")]
    StateLength {
        /// Length of the env's physics state.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// A solver state ([`Env::solver_state`]) does not have the env's length, or is not finite.
    #[error("solver state (warm start) has length {got}, expected {expected}, or is not finite")]
    SolverState {
        /// Length of the env's solver state.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// A physics state component is NaN or infinite.
    #[error("physics state[{index}] is not finite ({value})")]
    NonFiniteState {
        /// Index of the first non-finite component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An observation component passed to a reward, termination or drawing function is NaN
    /// or infinite.
    #[error("observation[{index}] is not finite ({value})")]
    NonFiniteObservation {
        /// Index of the first non-finite component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// An observation passed to a reward / termination function has the wrong length.
    #[error("observation has length {got}, expected {expected}")]
    ObservationLength {
        /// Length of the observation spec.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// A batch buffer's length is not a multiple of the row length, or the batches disagree.
    #[error("batch shape mismatch: {0}")]
    BatchShape(String),
    /// One row of a batch call ([`Env::reward_batch`]) failed: which row, and why.
    #[error("row {row} of the batch: {error}")]
    InRow {
        /// The row (0-based).
        row: usize,
        /// The row's own error.
        error: Box<EnvError>,
    },
    /// An action spec that cannot be sampled uniformly: an infinite bound, or low > high.
    #[error(
        "action spec component {index}: bounds [{low}, {high}] cannot be sampled uniformly (need \
         finite low <= high)"
    )]
    ActionSpec {
        /// The component.
        index: usize,
        /// Its lower bound.
        low: f64,
        /// Its upper bound.
        high: f64,
    },
    /// No task of that name.
    #[error("unknown task {name:?}; known tasks: {known}")]
    UnknownTask {
        /// The name asked for.
        name: String,
        /// The known task names, comma-separated.
        known: String,
    },
}

/// A box-shaped space: `dim` components, each with inclusive bounds (possibly infinite) and a name.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoxSpec {
    /// Lower bounds, one per component (`-inf` when unbounded).
    pub low: Vec<f64>,
    /// Upper bounds, one per component (`+inf` when unbounded).
    pub high: Vec<f64>,
    /// Component names, e.g. `"cart_x"`, `"pole_cos"`.
    pub names: Vec<String>,
}

impl BoxSpec {
    /// A spec from bounds and names (all three of the same length).
    pub fn new(low: &[f64], high: &[f64], names: &[&str]) -> Self {
        debug_assert!(low.len() == high.len() && low.len() == names.len());
        Self {
            low: low.to_vec(),
            high: high.to_vec(),
            names: names.iter().map(|s| s.to_string()).collect(),
        }
    }

    /// Number of components.
    pub fn dim(&self) -> usize {
        self.low.len()
    }
}

/// What one [`Env::step`] returns: the next observation (borrowed from the env's buffer, so a
/// step allocates nothing), the reward and the two episode-end flags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome<'a> {
    /// The observation after the step.
    pub obs: &'a [f64],
    /// The reward of the transition.
    pub reward: f64,
    /// The episode reached a terminal state (mountain car's goal): do not bootstrap.
    pub terminated: bool,
    /// The time limit was reached (1000 dm_control steps, 999 gymnasium steps): a truncation,
    /// bootstrap through it.
    pub truncated: bool,
}

/// An environment with gymnasium / dm_env semantics, deterministic given its seeds.
///
/// - `reset(Some(seed))` reseeds the env's RNG (ChaCha8) and draws an initial state;
///   `reset(None)` continues the RNG stream. A new env behaves as if seeded with 0.
/// - [`step`](Env::step) validates the action (length, finiteness) before touching anything, clips
///   it to the actuator range as the peer does and advances one control step. Stepping after an
///   episode ended keeps integrating (like gymnasium's unwrapped envs); reset to start a new one.
/// - The physics state ([`state`](Env::state) / [`set_state`](Env::set_state)) is the full
///   simulator state (it includes e.g. the reacher target), distinct from the observation.
/// - [`reward`](Env::reward) and [`terminal`](Env::terminal) are pure functions of
///   observations and the action: exactly what a model that predicts observations can evaluate
///   in imagination. `step` computes its reward and termination with the same functions.
pub trait Env: Send {
    /// The task name, as in [`crate::TASKS`].
    fn name(&self) -> &str;
    /// The observation space.
    fn observation_spec(&self) -> &BoxSpec;
    /// The action space (actions outside it are clipped like the peer does).
    fn action_spec(&self) -> &BoxSpec;
    /// Length of the physics state.
    fn state_dim(&self) -> usize;
    /// Seconds of simulated time per control step.
    fn control_timestep(&self) -> f64;
    /// The time limit in control steps (a truncation).
    fn max_episode_steps(&self) -> usize;
    /// Control steps since the last reset.
    fn elapsed_steps(&self) -> usize;

    /// Starts an episode: reseeds when `seed` is given, draws the initial state, returns the
    /// first observation.
    fn reset(&mut self, seed: Option<u64>) -> &[f64];
    /// Applies `action` for one control step.
    fn step(&mut self, action: &[f64]) -> Result<StepOutcome<'_>, EnvError>;
    /// The current observation.
    fn observation(&self) -> &[f64];
    /// The current physics state (layout documented per env).
    fn state(&self) -> &[f64];
    /// Sets the physics state (and recomputes the observation); does not change the step count.
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError>;
    /// The constraint solver's warm start (MuJoCo's `qacc_warmstart`): besides [`state`](Env::state)
    /// the one thing the next step depends on, since MuJoCo's solver stops early from where it
    /// starts. Empty for envs without a solver. A checkpoint saves both, so that a resumed run
    /// continues bit for bit (`set_state`, then [`set_solver_state`](Env::set_solver_state)).
    fn solver_state(&self) -> &[f64] {
        &[]
    }
    /// Restores [`solver_state`](Env::solver_state) (after `set_state`); its length must be the
    /// env's.
    fn set_solver_state(&mut self, solver: &[f64]) -> Result<(), EnvError> {
        check::solver_state(solver, 0)
    }

    /// The reward of the transition `obs --action--> next_obs`, computed from observations only.
    /// `action` is the raw (unclipped) action, as the peers' rewards use it. Wrong lengths and
    /// NaN or infinite values are errors ([`check::transition`]).
    fn reward(&self, obs: &[f64], action: &[f64], next_obs: &[f64]) -> Result<f64, EnvError>;
    /// The closed interval `(low, high)` that every reward lies in for actions inside the
    /// action spec, when the task declares one (`None`: not declared). A learned reward model
    /// must be able to output it (a tanh-bounded head covers dm_control's `[0, 1]`, not
    /// mountain car's goal reward of 100).
    fn reward_range(&self) -> Option<(f64, f64)> {
        None
    }
    /// Whether `next_obs` is a terminal observation (only mountain car has terminal states).
    /// A wrong length or a NaN or infinite value is an error ([`check::observation`]).
    fn terminal(&self, next_obs: &[f64]) -> Result<bool, EnvError> {
        check::observation(next_obs, self.observation_spec().dim())?;
        Ok(false)
    }
    /// [`reward`](Env::reward) over a batch of row-major rows: `obs` and `next_obs` hold
    /// `n x obs_dim`, `actions` `n x action_dim`, `out` `n` values. A row that [`reward`](Env::reward)
    /// refuses is an [`EnvError::InRow`] naming it.
    fn reward_batch(
        &self,
        obs: &[f64],
        actions: &[f64],
        next_obs: &[f64],
        out: &mut [f64],
    ) -> Result<(), EnvError> {
        let (od, ad, n) = (
            self.observation_spec().dim(),
            self.action_spec().dim(),
            out.len(),
        );
        if obs.len() != n * od || next_obs.len() != n * od || actions.len() != n * ad {
            return Err(EnvError::BatchShape(format!(
                "{n} rewards need obs and next_obs of {} values and actions of {} (got {}, {}, {})",
                n * od,
                n * ad,
                obs.len(),
                next_obs.len(),
                actions.len()
            )));
        }
        for i in 0..n {
            out[i] = self
                .reward(
                    &obs[i * od..(i + 1) * od],
                    &actions[i * ad..(i + 1) * ad],
                    &next_obs[i * od..(i + 1) * od],
                )
                .map_err(|e| EnvError::InRow {
                    row: i,
                    error: Box::new(e),
                })?;
        }
        Ok(())
    }

    /// What to draw for the current state.
    fn draw(&self) -> Drawing {
        // The current observation always has the right length and is finite.
        self.draw_observation(self.observation())
            .unwrap_or_default()
    }
    /// What to draw for an observation (e.g. one predicted by a model). A wrong length or a
    /// NaN or infinite value is an error ([`check::observation`]).
    fn draw_observation(&self, obs: &[f64]) -> Result<Drawing, EnvError>;

    /// A boxed copy of the env (state, RNG and step count included).
    fn box_clone(&self) -> Box<dyn Env>;
}

impl Clone for Box<dyn Env> {
    fn clone(&self) -> Self {
        self.box_clone()
    }
}
