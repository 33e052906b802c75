//! [`MujocoEnv`]: a MuJoCo model behind dynode-envs' [`Env`] trait, with dm_control's stepping
//! semantics; the tasks cheetah-run and walker-walk, and the generic "any MuJoCo XML" env.
//!
//! dm_control's conventions, reproduced call for call (dm_control 1.0.52, `rl/control.py`,
//! `mujoco/engine.py`, `suite/{base,cheetah,walker}.py`, `suite/utils/randomizers.py`):
//! - step: `ctrl = action` (raw: MuJoCo clamps it to `ctrlrange` in the actuator), then
//!   `Physics.step(n_sub_steps)` in its legacy form: `mj_step2`, `n - 1` times `mj_step`,
//!   `mj_step1` (RK4 models: `n` times `mj_step`, then `mj_step1`); observation and reward are
//!   read after that `mj_step1`.
//! - reset: `mj_resetData`, `mj_forward` without actuation, the task's `initialize_episode`,
//!   then `mj_forward` without actuation again (`after_reset`).
//! - set_state: writes qpos and qvel and runs `mj_forward` without actuation, keeping the rest
//!   of the data (e.g. the constraint solver's warm start), like assigning
//!   `physics.data.qpos/qvel` and calling `physics.forward()`.

use std::sync::{Arc, Mutex, PoisonError};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use dynode_envs::dmc::{Sigmoid, tolerance};
use dynode_envs::{BoxSpec, Color, Drawing, Env, EnvError, StepOutcome, check};

use crate::error::MujocoError;
use crate::ffi::{JointKind, Object, Sim};
use crate::locate;

/// dm_control's time limit for these tasks: 10 s of simulated time, as control steps.
pub const TIME_LIMIT: usize = 1000;
/// cheetah-run: the speed (m/s) of full reward.
pub const CHEETAH_RUN_SPEED: f64 = 10.0;
/// walker: torso height (m) of full standing reward.
pub const WALKER_STAND_HEIGHT: f64 = 1.2;
/// walker-walk: the speed (m/s) of full move reward.
pub const WALKER_WALK_SPEED: f64 = 1.0;
/// walker: dm_control's control timestep (s).
pub const WALKER_CONTROL_TIMESTEP: f64 = 0.025;

/// A reward for the generic env: `(obs, action, next_obs) -> reward`.
pub type RewardFn = Arc<dyn Fn(&[f64], &[f64], &[f64]) -> f64 + Send + Sync>;

/// The initial-state procedure of the generic env.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialState {
    /// The model's `qpos0` and zero velocities (`mj_resetData`).
    Model,
    /// dm_control's `randomize_limited_and_rotational_joints`: limited hinges and slides uniform
    /// in their range, unlimited hinges uniform in [-pi, pi], ball joints (and free joints'
    /// orientations) random unit quaternions.
    RandomizeJoints,
}

/// Configuration of the generic "any MuJoCo XML" env ([`MujocoEnv::from_xml`]).
#[derive(Clone)]
pub struct XmlEnvConfig {
    /// The env's name.
    pub name: String,
    /// Physics steps per control step.
    pub n_sub_steps: usize,
    /// Time limit (a truncation) in control steps.
    pub max_episode_steps: usize,
    /// Initial-state procedure.
    pub init: InitialState,
    /// The reward; 0 when `None`.
    pub reward: Option<RewardFn>,
}

impl Default for XmlEnvConfig {
    fn default() -> Self {
        Self {
            name: "mujoco-xml".into(),
            n_sub_steps: 1,
            max_episode_steps: TIME_LIMIT,
            init: InitialState::Model,
            reward: None,
        }
    }
}

impl std::fmt::Debug for XmlEnvConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("XmlEnvConfig")
            .field("name", &self.name)
            .field("n_sub_steps", &self.n_sub_steps)
            .field("max_episode_steps", &self.max_episode_steps)
            .field("init", &self.init)
            .field("reward", &self.reward.as_ref().map(|_| "fn"))
            .finish()
    }
}

#[derive(Clone)]
enum Task {
    CheetahRun,
    WalkerWalk {
        torso_z0: f64,
    },
    Xml {
        init: InitialState,
        reward: Option<RewardFn>,
    },
}

/// A MuJoCo simulation behind the [`Env`] trait.
///
/// Physics state: `qpos ++ qvel` (cheetah and walker: 9 + 9). Observations: cheetah
/// `qpos[1:] ++ qvel` (17); walker `(xx, xz)` of the 7 bodies' orientation, torso height, `qvel`
/// (24); generic `qpos ++ qvel`.
pub struct MujocoEnv {
    name: String,
    task: Task,
    sim: Sim,
    /// A second simulation of the same model for functions of observations (rewards of model
    /// predictions, drawings): never touches `sim`.
    scratch: Mutex<Sim>,
    n_sub_steps: usize,
    max_steps: usize,
    steps: usize,
    rng: ChaCha8Rng,
    torso: usize,
    state: Vec<f64>,
    obs: Vec<f64>,
    prev_obs: Vec<f64>,
    obs_spec: BoxSpec,
    act_spec: BoxSpec,
}

impl std::fmt::Debug for MujocoEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoEnv")
            .field("name", &self.name)
            .field("sim", &self.sim)
            .field("n_sub_steps", &self.n_sub_steps)
            .field("steps", &self.steps)
            .finish()
    }
}

fn model_err(what: impl Into<String>) -> MujocoError {
    MujocoError::Model(what.into())
}

/// The joint names of a model, in joint order.
fn joint_names(sim: &Sim) -> Vec<String> {
    (0..sim.sizes().njnt).map(|j| sim.joint(j).name).collect()
}

impl MujocoEnv {
    /// dm_control's cheetah-run on `suite/cheetah.xml` of the installed dm_control.
    pub fn cheetah_run() -> Result<Self, MujocoError> {
        let sim = Sim::load_xml(&locate::suite_xml("cheetah.xml")?)?;
        // The task's state names begin with its joints' (positions, then velocities).
        let want = &crate::CHEETAH_STATE[..9];
        let s = sim.sizes();
        if joint_names(&sim) != want || s.nq != 9 || s.nv != 9 || s.nu != 6 {
            return Err(model_err(format!(
                "cheetah.xml: expected joints {want:?}, nq = nv = 9, nu = 6, got {:?}, {s:?}",
                joint_names(&sim)
            )));
        }
        let mut names: Vec<String> = want[1..].iter().map(|j| j.to_string()).collect();
        names.extend(want.iter().map(|j| format!("{j}_vel")));
        let obs_spec = unbounded(names);
        Self::build("cheetah-run", Task::CheetahRun, sim, 1, obs_spec)
    }

    /// dm_control's walker-walk on `suite/walker.xml` of the installed dm_control.
    pub fn walker_walk() -> Result<Self, MujocoError> {
        let mut sim = Sim::load_xml(&locate::suite_xml("walker.xml")?)?;
        let joints = &crate::WALKER_STATE[..9];
        let bodies = [
            "torso",
            "right_thigh",
            "right_leg",
            "right_foot",
            "left_thigh",
            "left_leg",
            "left_foot",
        ];
        let s = sim.sizes();
        let body_names: Vec<String> = (1..s.nbody)
            .map(|b| sim.name(Object::Body, b).unwrap_or_default())
            .collect();
        if joint_names(&sim) != joints || body_names != bodies || s.nq != 9 || s.nu != 6 {
            return Err(model_err(format!(
                "walker.xml: expected joints {joints:?} and bodies {bodies:?}, got {:?}, {body_names:?}",
                joint_names(&sim)
            )));
        }
        // dm_control: n_sub_steps = control_timestep / physics timestep (0.025 / 0.0025).
        let n = (WALKER_CONTROL_TIMESTEP / sim.timestep()).round();
        if n < 1.0 || (n * sim.timestep() - WALKER_CONTROL_TIMESTEP).abs() > 1e-12 {
            return Err(model_err(format!(
                "walker.xml: timestep {} does not divide the control timestep",
                sim.timestep()
            )));
        }
        // The torso height at qpos0 (the body's z), to invert height -> rootz in rewards.
        sim.reset();
        sim.forward_without_actuation();
        let torso_z0 = sim.xpos()[3 + 2];
        let mut low = Vec::new();
        let mut high = Vec::new();
        let mut names = Vec::new();
        for b in bodies {
            for c in ["xx", "xz"] {
                names.push(format!("{b}_{c}"));
                low.push(-1.0);
                high.push(1.0);
            }
        }
        names.push("height".into());
        names.extend(joints.iter().map(|j| format!("{j}_vel")));
        low.resize(names.len(), f64::NEG_INFINITY);
        high.resize(names.len(), f64::INFINITY);
        let obs_spec = BoxSpec { low, high, names };
        Self::build(
            "walker-walk",
            Task::WalkerWalk { torso_z0 },
            sim,
            n as usize,
            obs_spec,
        )
    }

    /// The generic env on any MuJoCo model file: observation `qpos ++ qvel`, reward from
    /// `config.reward` (0 without), dm_control's stepping semantics.
    pub fn from_xml(path: &std::path::Path, config: XmlEnvConfig) -> Result<Self, MujocoError> {
        if config.n_sub_steps == 0 || config.max_episode_steps == 0 {
            return Err(model_err("n_sub_steps and max_episode_steps must be >= 1"));
        }
        let sim = Sim::load_xml(path)?;
        let names: Vec<String> = (0..sim.sizes().nq)
            .map(|i| format!("qpos{i}"))
            .chain((0..sim.sizes().nv).map(|i| format!("qvel{i}")))
            .collect();
        let task = Task::Xml {
            init: config.init,
            reward: config.reward,
        };
        let mut env = Self::build(
            &config.name,
            task,
            sim,
            config.n_sub_steps,
            unbounded(names),
        )?;
        env.max_steps = config.max_episode_steps;
        Ok(env)
    }

    fn build(
        name: &str,
        task: Task,
        sim: Sim,
        n_sub_steps: usize,
        obs_spec: BoxSpec,
    ) -> Result<Self, MujocoError> {
        let s = sim.sizes();
        let torso = match task {
            Task::Xml { .. } => 0,
            _ => sim
                .id(Object::Body, "torso")
                .ok_or_else(|| model_err("no body named torso"))?,
        };
        let (mut low, mut high, mut names) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..s.nu {
            let a = sim.actuator(i);
            let [lo, hi] = a.ctrlrange.unwrap_or([f64::NEG_INFINITY, f64::INFINITY]);
            low.push(lo);
            high.push(hi);
            names.push(if a.name.is_empty() {
                format!("ctrl{i}")
            } else {
                a.name
            });
        }
        let scratch = Mutex::new(sim.clone());
        let mut env = Self {
            name: name.to_string(),
            task,
            sim,
            scratch,
            n_sub_steps,
            max_steps: TIME_LIMIT,
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
            torso,
            state: vec![0.0; s.nq + s.nv],
            obs: vec![0.0; obs_spec.dim()],
            prev_obs: vec![0.0; obs_spec.dim()],
            obs_spec,
            act_spec: BoxSpec { low, high, names },
        };
        env.reset(Some(0));
        Ok(env)
    }

    /// The simulation (model and data), read-only: body poses, sensors, sizes...
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// Physics steps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        // numpy's RandomState.uniform: low + (high - low) * random().
        lo + (hi - lo) * self.rng.random::<f64>()
    }

    fn randn(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    /// dm_control's `randomizers.randomize_limited_and_rotational_joints`.
    fn randomize_joints(&mut self) {
        for j in 0..self.sim.sizes().njnt {
            let jt = self.sim.joint(j);
            let a = jt.qpos_adr;
            let [lo, hi] = jt.range;
            match (jt.kind, jt.limited) {
                (JointKind::Hinge | JointKind::Slide, true) => {
                    let v = self.uniform(lo, hi);
                    self.sim.qpos_mut()[a] = v;
                }
                (JointKind::Hinge, false) => {
                    let v = self.uniform(-std::f64::consts::PI, std::f64::consts::PI);
                    self.sim.qpos_mut()[a] = v;
                }
                (JointKind::Ball, true) => {
                    // random_limited_quaternion: axis ~ randn(3) normalised, angle ~ U(0, limit).
                    let axis = [self.randn(), self.randn(), self.randn()];
                    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                    let angle = self.rng.random::<f64>() * hi;
                    let (s, c) = (0.5 * angle).sin_cos();
                    let q = [c, s * axis[0] / n, s * axis[1] / n, s * axis[2] / n];
                    self.sim.qpos_mut()[a..a + 4].copy_from_slice(&q);
                }
                (JointKind::Ball, false) => {
                    let q = [self.randn(), self.randn(), self.randn(), self.randn()];
                    self.set_unit_quat(a, q);
                }
                (JointKind::Free, _) => {
                    // dm_control draws rand(4) here (not randn), kept for its benchmarks.
                    let q: [f64; 4] = std::array::from_fn(|_| self.rng.random::<f64>());
                    self.set_unit_quat(a + 3, q);
                }
                (JointKind::Slide, false) => {}
            }
        }
    }

    fn set_unit_quat(&mut self, adr: usize, q: [f64; 4]) {
        let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
        let qpos = self.sim.qpos_mut();
        for k in 0..4 {
            qpos[adr + k] = q[k] / n;
        }
    }

    /// Copies state and observation out of the simulation.
    fn refresh(&mut self) {
        let (nq, nv) = (self.sim.sizes().nq, self.sim.sizes().nv);
        self.state[..nq].copy_from_slice(self.sim.qpos());
        self.state[nq..nq + nv].copy_from_slice(self.sim.qvel());
        let obs = &mut self.obs;
        match self.task {
            Task::CheetahRun => {
                obs[..nq - 1].copy_from_slice(&self.sim.qpos()[1..]);
                obs[nq - 1..].copy_from_slice(self.sim.qvel());
            }
            Task::WalkerWalk { .. } => {
                let xmat = self.sim.xmat();
                let nb = self.sim.sizes().nbody;
                for b in 1..nb {
                    obs[2 * (b - 1)] = xmat[9 * b];
                    obs[2 * (b - 1) + 1] = xmat[9 * b + 2];
                }
                let h = 2 * (nb - 1);
                obs[h] = self.sim.xpos()[3 * self.torso + 2];
                obs[h + 1..].copy_from_slice(self.sim.qvel());
            }
            Task::Xml { .. } => obs.copy_from_slice(&self.state),
        }
    }

    /// Puts the configuration an observation describes into `scratch` (qpos, qvel) and runs the
    /// kinematics: body poses and subtree COM velocities. The horizontal root position, which no
    /// observation holds, is 0.
    fn scratch_from_obs(&self, scratch: &mut Sim, obs: &[f64]) {
        let nq = scratch.sizes().nq;
        match self.task {
            Task::CheetahRun => {
                let q = scratch.qpos_mut();
                q[0] = 0.0;
                q[1..].copy_from_slice(&obs[..nq - 1]);
                scratch.qvel_mut().copy_from_slice(&obs[nq - 1..]);
            }
            Task::WalkerWalk { torso_z0 } => {
                // Body b's pitch th_b = atan2(xz, xx); rooty = th_torso; a joint (axis -y)
                // between parent p and child c has q = th_p - th_c, wrapped to (-pi, pi].
                let nb = scratch.sizes().nbody;
                let th: Vec<f64> = (0..nb)
                    .map(|b| {
                        if b == 0 {
                            0.0
                        } else {
                            obs[2 * (b - 1) + 1].atan2(obs[2 * (b - 1)])
                        }
                    })
                    .collect();
                let parents: Vec<usize> = (0..nb).map(|b| scratch.body_parent(b)).collect();
                let h = 2 * (nb - 1);
                let q = scratch.qpos_mut();
                q[0] = obs[h] - torso_z0;
                q[1] = 0.0;
                q[2] = th[1];
                for b in 2..nb {
                    q[b + 1] = wrap_angle(th[parents[b]] - th[b]);
                }
                scratch.qvel_mut().copy_from_slice(&obs[h + 1..]);
            }
            Task::Xml { .. } => {
                scratch.qpos_mut().copy_from_slice(&obs[..nq]);
                scratch.qvel_mut().copy_from_slice(&obs[nq..]);
            }
        }
        scratch.kinematics_and_velocities();
    }

    fn reward_of(&self, obs: &[f64], action: &[f64], next: &[f64]) -> f64 {
        match &self.task {
            Task::Xml { reward, .. } => reward.as_ref().map_or(0.0, |f| f(obs, action, next)),
            Task::CheetahRun => {
                let mut s = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
                self.scratch_from_obs(&mut s, next);
                let speed = s.subtree_linvel()[3 * self.torso];
                tolerance(
                    speed,
                    CHEETAH_RUN_SPEED,
                    f64::INFINITY,
                    CHEETAH_RUN_SPEED,
                    Sigmoid::Linear,
                    0.0,
                )
            }
            Task::WalkerWalk { .. } => {
                let mut s = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
                self.scratch_from_obs(&mut s, next);
                let vx = s.subtree_linvel()[3 * self.torso];
                let height = next[2 * (s.sizes().nbody - 1)];
                // dm_control's torso xmat zz: for a rotation about y it is the same product as
                // xx (obs[0]), bit for bit (mju_quat2Mat with zero x, z quaternion components).
                let upright = (1.0 + next[0]) / 2.0;
                walker_reward(height, upright, vx)
            }
        }
    }
}

/// dm_control's walker-walk reward from torso height, upright (`(1 + zz) / 2`) and COM speed.
pub fn walker_reward(height: f64, upright: f64, vx: f64) -> f64 {
    let standing = tolerance(
        height,
        WALKER_STAND_HEIGHT,
        f64::INFINITY,
        WALKER_STAND_HEIGHT / 2.0,
        Sigmoid::Gaussian,
        0.1,
    );
    let stand = (3.0 * standing + upright) / 4.0;
    let moving = tolerance(
        vx,
        WALKER_WALK_SPEED,
        f64::INFINITY,
        WALKER_WALK_SPEED / 2.0,
        Sigmoid::Linear,
        0.5,
    );
    stand * (5.0 * moving + 1.0) / 6.0
}

fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let w = a - two_pi * (a / two_pi).round();
    if w <= -std::f64::consts::PI {
        w + two_pi
    } else {
        w
    }
}

fn unbounded(names: Vec<String>) -> BoxSpec {
    BoxSpec {
        low: vec![f64::NEG_INFINITY; names.len()],
        high: vec![f64::INFINITY; names.len()],
        names,
    }
}

impl Env for MujocoEnv {
    fn name(&self) -> &str {
        &self.name
    }
    fn observation_spec(&self) -> &BoxSpec {
        &self.obs_spec
    }
    fn action_spec(&self) -> &BoxSpec {
        &self.act_spec
    }
    fn state_dim(&self) -> usize {
        self.state.len()
    }
    fn control_timestep(&self) -> f64 {
        self.sim.timestep() * self.n_sub_steps as f64
    }
    fn max_episode_steps(&self) -> usize {
        self.max_steps
    }
    fn elapsed_steps(&self) -> usize {
        self.steps
    }
    /// dm_control's tasks: products of tolerances, in `[0, 1]`; an XML model's own reward
    /// declares none.
    fn reward_range(&self) -> Option<(f64, f64)> {
        match self.task {
            Task::CheetahRun | Task::WalkerWalk { .. } => Some((0.0, 1.0)),
            Task::Xml { .. } => None,
        }
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        // Physics.reset_context(): reset, then the task's initialize_episode, then after_reset.
        self.sim.reset();
        self.sim.forward_without_actuation();
        match self.task {
            Task::CheetahRun => {
                // Limited joints uniform in their range, then 200 steps to settle, time = 0.
                for j in 0..self.sim.sizes().njnt {
                    let jt = self.sim.joint(j);
                    if jt.limited {
                        let v = self.uniform(jt.range[0], jt.range[1]);
                        self.sim.qpos_mut()[jt.qpos_adr] = v;
                    }
                }
                self.sim.step_dm_control(200);
                self.sim.set_time(0.0);
            }
            Task::WalkerWalk { .. } => self.randomize_joints(),
            Task::Xml { init, .. } => {
                if init == InitialState::RandomizeJoints {
                    self.randomize_joints();
                }
            }
        }
        self.sim.forward_without_actuation();
        self.steps = 0;
        self.refresh();
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome<'_>, EnvError> {
        check::action(action, self.act_spec.dim())?;
        self.sim.ctrl_mut().copy_from_slice(action);
        self.sim.step_dm_control(self.n_sub_steps);
        self.steps += 1;
        std::mem::swap(&mut self.obs, &mut self.prev_obs);
        self.refresh();
        let reward = self.reward_of(&self.prev_obs, action, &self.obs);
        Ok(StepOutcome {
            obs: &self.obs,
            reward,
            terminated: false,
            truncated: self.steps >= self.max_steps,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn state(&self) -> &[f64] {
        &self.state
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        check::state(state, self.state.len())?;
        let nq = self.sim.sizes().nq;
        self.sim.qpos_mut().copy_from_slice(&state[..nq]);
        self.sim.qvel_mut().copy_from_slice(&state[nq..]);
        self.sim.forward_without_actuation();
        self.refresh();
        Ok(())
    }

    fn solver_state(&self) -> &[f64] {
        self.sim.qacc_warmstart()
    }

    fn set_solver_state(&mut self, solver: &[f64]) -> Result<(), EnvError> {
        check::solver_state(solver, self.sim.sizes().nv)?;
        self.sim.qacc_warmstart_mut().copy_from_slice(solver);
        Ok(())
    }

    fn reward(&self, obs: &[f64], action: &[f64], next_obs: &[f64]) -> Result<f64, EnvError> {
        check::transition(
            obs,
            action,
            next_obs,
            self.obs_spec.dim(),
            self.act_spec.dim(),
        )?;
        Ok(self.reward_of(obs, action, next_obs))
    }

    fn draw_observation(&self, obs: &[f64]) -> Result<Drawing, EnvError> {
        check::observation(obs, self.obs_spec.dim())?;
        let mut s = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
        self.scratch_from_obs(&mut s, obs);
        // The x-z plane: a line from each body's frame to its parent's, a dot per body.
        let xpos = s.xpos();
        let nb = s.sizes().nbody;
        let root = if nb > 1 {
            [xpos[3], xpos[5]]
        } else {
            [0.0, 0.0]
        };
        let mut d = Drawing::new([root[0] - 2.0, -0.5], [root[0] + 2.0, 2.5]);
        d.line(
            "ground",
            [root[0] - 2.0, 0.0],
            [root[0] + 2.0, 0.0],
            0.01,
            Color::rgb(120, 120, 120),
        );
        for b in 1..nb {
            let p = s.body_parent(b);
            let name = s
                .name(Object::Body, b)
                .unwrap_or_else(|| format!("body{b}"));
            let at = [xpos[3 * b], xpos[3 * b + 2]];
            if p > 0 {
                d.line(
                    &name,
                    [xpos[3 * p], xpos[3 * p + 2]],
                    at,
                    0.04,
                    Color::rgb(200, 120, 50),
                );
            }
            d.circle(&format!("{name}_frame"), at, 0.03, Color::rgb(60, 110, 200));
        }
        Ok(d)
    }

    fn box_clone(&self) -> Box<dyn Env> {
        let scratch = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
        Box::new(MujocoEnv {
            name: self.name.clone(),
            task: self.task.clone(),
            sim: self.sim.clone(),
            scratch: Mutex::new(scratch.clone()),
            n_sub_steps: self.n_sub_steps,
            max_steps: self.max_steps,
            steps: self.steps,
            rng: self.rng.clone(),
            torso: self.torso,
            state: self.state.clone(),
            obs: self.obs.clone(),
            prev_obs: self.prev_obs.clone(),
            obs_spec: self.obs_spec.clone(),
            act_spec: self.act_spec.clone(),
        })
    }
}
