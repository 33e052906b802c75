//! gymnasium's `MountainCarContinuous-v0`, reproduced in its float32 state arithmetic.
//!
//! Physics state (2) = observation (2): `[position, velocity]`. Action (1): force in `[-1, 1]`.
//!
//! gymnasium keeps the state in a float32 array after every step and computes a step with NumPy 2
//! scalar rules (NEP 50): float32 scalars combined with Python floats stay float32, `math.cos`
//! works in double. Right after `reset` the state is a float64 array (the observation returned is
//! its float32 rounding), so the first step runs in double. This module replays those rules
//! operation by operation (a small NumPy-scalar type), which makes trajectories identical to
//! gymnasium's, bit for bit. A state whose components are all exactly representable in float32
//! is treated as gymnasium's float32 state, any other as the float64 state right after a reset.
//!
//! The action is used as gymnasium's float32 action array would be: rounded to float32 first.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::check;
use crate::draw::{Color, Drawing};
use crate::env::{BoxSpec, Env, EnvError, StepOutcome};
use crate::numpy_rng::NumpyPcg64;

/// gymnasium's `TimeLimit` for this env: 999 steps.
pub const TIME_LIMIT: usize = 999;
/// Lowest position (the left wall).
pub const MIN_POSITION: f64 = -1.2;
/// Highest position.
pub const MAX_POSITION: f64 = 0.6;
/// Speed limit.
pub const MAX_SPEED: f64 = 0.07;
/// The goal position.
pub const GOAL_POSITION: f64 = 0.45;
const POWER: f64 = 0.0015;

/// A NumPy 2 scalar: `np.float32`, `np.float64`, or a (weakly typed) Python float.
#[derive(Debug, Clone, Copy)]
enum Np {
    F32(f32),
    F64(f64),
    Py(f64),
}

impl Np {
    fn val(self) -> f64 {
        match self {
            Np::F32(x) => x as f64,
            Np::F64(x) | Np::Py(x) => x,
        }
    }

    /// Applies a binary operation with NEP 50 promotion: float32 with a Python float stays
    /// float32 (the Python float is first cast to float32), anything with float64 is float64.
    #[inline]
    fn binop(self, o: Np, f32op: fn(f32, f32) -> f32, f64op: fn(f64, f64) -> f64) -> Np {
        match (self, o) {
            (Np::F32(a), Np::F32(b)) => Np::F32(f32op(a, b)),
            (Np::F32(a), Np::Py(b)) => Np::F32(f32op(a, b as f32)),
            (Np::Py(a), Np::F32(b)) => Np::F32(f32op(a as f32, b)),
            (Np::Py(a), Np::Py(b)) => Np::Py(f64op(a, b)),
            (a, b) => Np::F64(f64op(a.val(), b.val())),
        }
    }
    fn add(self, o: Np) -> Np {
        self.binop(o, |a, b| a + b, |a, b| a + b)
    }
    fn sub(self, o: Np) -> Np {
        self.binop(o, |a, b| a - b, |a, b| a - b)
    }
    fn mul(self, o: Np) -> Np {
        self.binop(o, |a, b| a * b, |a, b| a * b)
    }
    /// Comparisons promote like arithmetic: float32 against a Python float compares in float32.
    fn cmp_vals(self, o: Np) -> (f64, f64) {
        match (self, o) {
            (Np::F32(a), Np::Py(b)) => (a as f64, b as f32 as f64),
            (Np::Py(a), Np::F32(b)) => (a as f32 as f64, b as f64),
            (a, b) => (a.val(), b.val()),
        }
    }
    fn gt(self, o: Np) -> bool {
        let (a, b) = self.cmp_vals(o);
        a > b
    }
    fn lt(self, o: Np) -> bool {
        let (a, b) = self.cmp_vals(o);
        a < b
    }
    fn ge(self, o: Np) -> bool {
        let (a, b) = self.cmp_vals(o);
        a >= b
    }
    fn eq(self, o: Np) -> bool {
        let (a, b) = self.cmp_vals(o);
        a == b
    }
    /// `np.array([.], dtype=np.float32)`: rounds to float32.
    fn to_f32(self) -> f64 {
        match self {
            Np::F32(x) => x as f64,
            Np::F64(x) | Np::Py(x) => x as f32 as f64,
        }
    }
}

fn is_f32(x: f64) -> bool {
    (x as f32 as f64) == x
}

/// gymnasium's `step` on state `[p, v]` with float32 action `a`; returns the new (float32)
/// state and whether it is terminal. Operation by operation as in gymnasium's source.
fn gym_step(state: [f64; 2], a: f32) -> ([f64; 2], bool) {
    let wrap = if is_f32(state[0]) && is_f32(state[1]) {
        |x: f64| Np::F32(x as f32)
    } else {
        Np::F64
    };
    let mut position = wrap(state[0]);
    let mut velocity = wrap(state[1]);
    let a = Np::F32(a);
    // force = min(max(action[0], min_action), max_action)
    let force = if Np::Py(-1.0).gt(a) { Np::Py(-1.0) } else { a };
    let force = if Np::Py(1.0).lt(force) {
        Np::Py(1.0)
    } else {
        force
    };
    // velocity += force * power - 0.0025 * math.cos(3 * position)
    let three_p = match position {
        Np::F32(p) => Np::F32(3.0 * p),
        other => Np::F64(3.0 * other.val()),
    };
    let cos = Np::Py(0.0025 * three_p.val().cos());
    velocity = velocity.add(force.mul(Np::Py(POWER)).sub(cos));
    if velocity.gt(Np::Py(MAX_SPEED)) {
        velocity = Np::Py(MAX_SPEED);
    }
    if velocity.lt(Np::Py(-MAX_SPEED)) {
        velocity = Np::Py(-MAX_SPEED);
    }
    position = position.add(velocity);
    if position.gt(Np::Py(MAX_POSITION)) {
        position = Np::Py(MAX_POSITION);
    }
    if position.lt(Np::Py(MIN_POSITION)) {
        position = Np::Py(MIN_POSITION);
    }
    if position.eq(Np::Py(MIN_POSITION)) && velocity.lt(Np::Py(0.0)) {
        velocity = Np::Py(0.0);
    }
    let terminated = position.ge(Np::Py(GOAL_POSITION)) && velocity.ge(Np::Py(0.0));
    ([position.to_f32(), velocity.to_f32()], terminated)
}

/// Whether a (float32) observation is at the goal, as gymnasium decides it for a float32 state:
/// `position >= 0.45` and `velocity >= 0`, compared in float32.
#[inline]
pub fn terminal_from_obs(next_obs: &[f64; 2]) -> bool {
    let p = Np::F32(next_obs[0] as f32);
    let v = Np::F32(next_obs[1] as f32);
    p.ge(Np::Py(GOAL_POSITION)) && v.ge(Np::Py(0.0))
}

/// gymnasium's reward: `100 terminated - 0.1 a^2` with the raw (unclipped, float32) action.
#[inline]
pub fn reward_of(terminated: bool, a: f64) -> f64 {
    let a = a as f32 as f64;
    let base = if terminated { 100.0 } else { 0.0 };
    base - a * a * 0.1
}

/// The exact initial state of gymnasium's `MountainCarContinuous-v0` after `reset(seed=seed)`
/// (float64 position from NumPy's PCG64 stream, velocity 0).
pub fn gymnasium_initial_state(seed: u64) -> [f64; 2] {
    [NumpyPcg64::new(seed).uniform(-0.6, -0.4), 0.0]
}

/// The continuous mountain car environment.
#[derive(Debug, Clone)]
pub struct MountainCar {
    state: [f64; 2],
    obs: [f64; 2],
    steps: usize,
    rng: ChaCha8Rng,
    obs_spec: BoxSpec,
    act_spec: BoxSpec,
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl MountainCar {
    /// A mountain car in its initial state for seed 0.
    pub fn new() -> Self {
        let mut env = Self {
            state: [0.0; 2],
            obs: [0.0; 2],
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
            obs_spec: BoxSpec::new(
                &[MIN_POSITION, -MAX_SPEED],
                &[MAX_POSITION, MAX_SPEED],
                &["position", "velocity"],
            ),
            act_spec: BoxSpec::new(&[-1.0], &[1.0], &["force"]),
        };
        env.reset(Some(0));
        env
    }

    /// Resets to exactly the state gymnasium's `reset(seed=seed)` draws (NumPy's RNG stream, not
    /// this env's ChaCha8 one); returns the observation.
    pub fn reset_like_gymnasium(&mut self, seed: u64) -> &[f64] {
        self.state = gymnasium_initial_state(seed);
        self.observe();
        self.steps = 0;
        &self.obs
    }

    fn observe(&mut self) {
        self.obs = [self.state[0] as f32 as f64, self.state[1] as f32 as f64];
    }
}

impl Env for MountainCar {
    fn name(&self) -> &str {
        "mountaincar-continuous"
    }
    fn observation_spec(&self) -> &BoxSpec {
        &self.obs_spec
    }
    fn action_spec(&self) -> &BoxSpec {
        &self.act_spec
    }
    fn state_dim(&self) -> usize {
        2
    }
    /// Gym has no time unit: one step is one unit.
    fn control_timestep(&self) -> f64 {
        1.0
    }
    fn max_episode_steps(&self) -> usize {
        TIME_LIMIT
    }
    /// `100 terminated - 0.1 a^2` with `a` inside the action spec: `[-0.1 a_max^2, 100]`.
    fn reward_range(&self) -> Option<(f64, f64)> {
        let spec = self.action_spec();
        let a_max = spec.low[0].abs().max(spec.high[0].abs());
        Some((reward_of(false, a_max), reward_of(true, 0.0)))
    }
    fn elapsed_steps(&self) -> usize {
        self.steps
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        let u: f64 = self.rng.random();
        self.state = [-0.6 + (-0.4 - -0.6) * u, 0.0];
        self.observe();
        self.steps = 0;
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome<'_>, EnvError> {
        check::action(action, 1)?;
        let (state, terminated) = gym_step(self.state, action[0] as f32);
        self.state = state;
        self.observe();
        self.steps += 1;
        Ok(StepOutcome {
            obs: &self.obs,
            reward: reward_of(terminated, action[0]),
            terminated,
            truncated: self.steps >= TIME_LIMIT,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn state(&self) -> &[f64] {
        &self.state
    }
    fn set_state(&mut self, state: &[f64]) -> Result<(), EnvError> {
        check::state(state, 2)?;
        self.state.copy_from_slice(state);
        self.observe();
        Ok(())
    }

    fn reward(&self, obs: &[f64], action: &[f64], next_obs: &[f64]) -> Result<f64, EnvError> {
        check::transition(obs, action, next_obs, 2, 1)?;
        Ok(reward_of(
            terminal_from_obs(&[next_obs[0], next_obs[1]]),
            action[0],
        ))
    }

    fn terminal(&self, next_obs: &[f64]) -> Result<bool, EnvError> {
        check::observation(next_obs, 2)?;
        Ok(terminal_from_obs(&[next_obs[0], next_obs[1]]))
    }

    fn draw_observation(&self, obs: &[f64]) -> Result<Drawing, EnvError> {
        check::observation(obs, 2)?;
        // gymnasium's rendering: height(p) = 0.45 sin(3p) + 0.55, car tilted by atan(dh/dp).
        let height = |p: f64| 0.45 * (3.0 * p).sin() + 0.55;
        let mut d = Drawing::new([MIN_POSITION - 0.05, -0.05], [MAX_POSITION + 0.05, 1.15]);
        let hill = (0..=100)
            .map(|i| {
                let p = MIN_POSITION + (MAX_POSITION - MIN_POSITION) * i as f64 / 100.0;
                [p, height(p)]
            })
            .collect();
        d.polyline("hill", hill, 0.01, Color::rgb(90, 90, 90));
        let g = [GOAL_POSITION, height(GOAL_POSITION)];
        d.line("flag", g, [g[0], g[1] + 0.1], 0.008, Color::rgb(40, 40, 40));
        let p = obs[0];
        let angle = (1.35 * (3.0 * p).cos()).atan();
        let (s, c) = angle.sin_cos();
        let center = [p - 0.03 * s, height(p) + 0.03 * c];
        d.rect("car", center, [0.06, 0.03], angle, Color::rgb(200, 60, 60));
        Ok(d)
    }

    fn box_clone(&self) -> Box<dyn Env> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float32_state_after_a_step() {
        let mut env = MountainCar::new();
        env.reset_like_gymnasium(0);
        assert!(
            !is_f32(env.state()[0]),
            "gymnasium's reset state is float64"
        );
        env.step(&[0.3]).unwrap();
        assert!(env.state().iter().all(|&x| is_f32(x)));
    }

    #[test]
    fn goal_is_terminal_and_rewarded() {
        let mut env = MountainCar::new();
        env.set_state(&[0.449, 0.01]).unwrap();
        let out = env.step(&[1.5]).unwrap();
        assert!(out.terminated);
        // raw action in the reward: 100 - 0.1 * 1.5^2
        assert!((out.reward - (100.0 - 0.225)).abs() < 1e-12);
        let (reward, obs) = (out.reward, out.obs.to_vec());
        let (lo, hi) = env.reward_range().unwrap();
        assert!(lo <= reward && reward <= hi, "{reward}");
        assert!(env.terminal(&obs).unwrap());
    }

    #[test]
    fn left_wall_stops_the_car() {
        let mut env = MountainCar::new();
        env.set_state(&[-1.19, -0.05]).unwrap();
        env.step(&[-1.0]).unwrap();
        assert_eq!(env.state(), &[MIN_POSITION as f32 as f64, 0.0]);
    }
}
