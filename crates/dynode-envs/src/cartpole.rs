//! dm_control's cartpole (tasks `swingup` and `balance`): a cart on a soft-limited slider with a
//! hinged pole, integrated with RK4 at 0.01 s as MuJoCo does.
//!
//! Physics state (4): `[x, th, xd, thd]` (cart position, pole angle with 0 upright and `th > 0`
//! tipping the pole towards `+x`, and their velocities; `th` is not wrapped).
//! Observation (5): `[x, cos th, sin th, xd, thd]` (dm_control's `position`, `velocity`).
//! Action (1): motor command in `[-1, 1]`; the force is `10 clip(u, -1, 1)`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::check;
use crate::dmc::{Sigmoid, SoftLimit, newton_2dof, tolerance};
use crate::draw::{Color, Drawing};
use crate::env::{BoxSpec, Env, EnvError, StepOutcome};

/// Physics (= control) timestep.
pub const TIMESTEP: f64 = 0.01;
/// dm_control's episode length in control steps.
pub const TIME_LIMIT: usize = 1000;
/// Half range of the slider.
pub const SLIDER_RANGE: f64 = 1.8;

const GRAVITY: f64 = 9.81;
const CART_MASS: f64 = 1.0;
const POLE_MASS: f64 = 0.1;
/// Pole centre of mass from the hinge (capsule from 0 to 1).
const POLE_COM: f64 = 0.5;
const POLE_RADIUS: f64 = 0.045;
const SLIDER_DAMPING: f64 = 5e-4;
const HINGE_DAMPING: f64 = 2e-6;
const GEAR: f64 = 10.0;

/// MuJoCo's transverse inertia of the pole capsule about its centre (radius 0.045, length 1,
/// mass 0.1): cylinder plus two hemispheres, the mass shared in proportion to the volumes.
const POLE_INERTIA: f64 = {
    let (r, h) = (POLE_RADIUS, 2.0 * POLE_COM);
    let sphere = 4.0 * std::f64::consts::PI * r * r * r / 3.0;
    let cylinder = std::f64::consts::PI * r * r * h;
    let scale = POLE_MASS / (sphere + cylinder);
    let (ms, mc) = (sphere * scale, cylinder * scale);
    mc * (3.0 * r * r + h * h) / 12.0 + ms * (2.0 * r * r / 5.0 + h * h / 4.0 + 3.0 * h * r / 8.0)
};
const M00: f64 = CART_MASS + POLE_MASS;
const M11: f64 = POLE_INERTIA + POLE_MASS * POLE_COM * POLE_COM;
const ML: f64 = POLE_MASS * POLE_COM;
/// `dof_invweight0` of the slider: `(M^-1)_00` at `th = 0`.
const SLIDER_INVWEIGHT0: f64 = M11 / (M00 * M11 - ML * ML);
const SLIDER_LIMIT: SoftLimit =
    SoftLimit::new(-SLIDER_RANGE, SLIDER_RANGE, 0.08, SLIDER_INVWEIGHT0);

/// The two cartpole tasks (they differ only in the initial state).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CartpoleTask {
    /// Pole starts hanging down (`th ~ pi`).
    Swingup,
    /// Pole starts near upright.
    Balance,
}

/// The time derivative of `[x, th, xd, thd]` under force `force`, slider limit included, with
/// the limit force as MuJoCo's Newton solver finds it from the warmstart `ws`.
#[inline]
fn derivative(s: &[f64; 4], force: f64, ws: &[f64; 2]) -> [f64; 4] {
    let [x, th, xd, thd] = *s;
    let (sn, cs) = th.sin_cos();
    let m01 = ML * cs;
    let det = M00 * M11 - m01 * m01;
    let (i00, i01, i11) = (M11 / det, -m01 / det, M00 / det);
    let f0 = force - SLIDER_DAMPING * xd + ML * sn * thd * thd;
    let f1 = POLE_MASS * GRAVITY * POLE_COM * sn - HINGE_DAMPING * thd;
    let a0 = i00 * f0 + i01 * f1;
    let a1 = i01 * f0 + i11 * f1;
    let Some(row) = SLIDER_LIMIT.row(x, xd) else {
        return [xd, thd, a0, a1];
    };
    let m = [[M00, m01], [m01, M11]];
    let [b0, b1] = newton_2dof(&m, &[f0, f1], &[a0, a1], ws, 0, &row);
    [xd, thd, b0, b1]
}

/// One RK4 step of `h` with the force held constant, as `mj_RungeKutta` does it: every stage
/// warm-starts the solver from `ws` (MuJoCo's `qacc_warmstart`), which the step then sets to
/// the last stage's acceleration.
#[inline]
pub(crate) fn rk4_step(s: &[f64; 4], force: f64, h: f64, ws: &mut [f64; 2]) -> [f64; 4] {
    let add = |a: &[f64; 4], k: &[f64; 4], c: f64| {
        [
            a[0] + c * k[0],
            a[1] + c * k[1],
            a[2] + c * k[2],
            a[3] + c * k[3],
        ]
    };
    let k1 = derivative(s, force, ws);
    let k2 = derivative(&add(s, &k1, h / 2.0), force, ws);
    let k3 = derivative(&add(s, &k2, h / 2.0), force, ws);
    let k4 = derivative(&add(s, &k3, h), force, ws);
    *ws = [k4[2], k4[3]];
    let mut out = [0.0; 4];
    for i in 0..4 {
        out[i] = s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

/// The smooth cartpole reward of dm_control (both tasks), from the next observation and the raw
/// action: `upright * small_control * small_velocity * centered`.
#[inline]
pub fn reward_from_obs(next_obs: &[f64; 5], u: f64) -> f64 {
    let upright = (next_obs[1] + 1.0) / 2.0;
    let centered = (1.0 + tolerance(next_obs[0], 0.0, 0.0, 2.0, Sigmoid::Gaussian, 0.1)) / 2.0;
    let small_control = (4.0 + tolerance(u, 0.0, 0.0, 1.0, Sigmoid::Quadratic, 0.0)) / 5.0;
    let small_velocity =
        (1.0 + tolerance(next_obs[4], 0.0, 0.0, 5.0, Sigmoid::Gaussian, 0.1)) / 2.0;
    upright * small_control * small_velocity * centered
}

fn observe(s: &[f64; 4]) -> [f64; 5] {
    let (sn, cs) = s[1].sin_cos();
    [s[0], cs, sn, s[2], s[3]]
}

/// The cartpole environment.
#[derive(Debug, Clone)]
pub struct Cartpole {
    task: CartpoleTask,
    state: [f64; 4],
    /// MuJoCo's `qacc_warmstart`: the solver's start, so part of the dynamics (zero after
    /// reset, as in dm_control; kept by `set_state`, as writing `qpos`/`qvel` keeps it).
    qacc_warmstart: [f64; 2],
    obs: [f64; 5],
    steps: usize,
    rng: ChaCha8Rng,
    obs_spec: BoxSpec,
    act_spec: BoxSpec,
}

impl Cartpole {
    /// A cartpole for `task`, in its initial state for seed 0.
    pub fn new(task: CartpoleTask) -> Self {
        let inf = f64::INFINITY;
        let mut env = Self {
            task,
            state: [0.0; 4],
            qacc_warmstart: [0.0; 2],
            obs: [0.0; 5],
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
            obs_spec: BoxSpec::new(
                &[-inf, -1.0, -1.0, -inf, -inf],
                &[inf, 1.0, 1.0, inf, inf],
                &["cart_x", "pole_cos", "pole_sin", "cart_xd", "pole_thd"],
            ),
            act_spec: BoxSpec::new(&[-1.0], &[1.0], &["slider_motor"]),
        };
        env.reset(Some(0));
        env
    }

    /// The task.
    pub fn task(&self) -> CartpoleTask {
        self.task
    }

    fn randn(&mut self) -> f64 {
        self.rng.sample(StandardNormal)
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.random::<f64>()
    }
}

impl Env for Cartpole {
    fn name(&self) -> &str {
        match self.task {
            CartpoleTask::Swingup => "cartpole-swingup",
            CartpoleTask::Balance => "cartpole-balance",
        }
    }
    fn observation_spec(&self) -> &BoxSpec {
        &self.obs_spec
    }
    fn action_spec(&self) -> &BoxSpec {
        &self.act_spec
    }
    fn state_dim(&self) -> usize {
        4
    }
    fn control_timestep(&self) -> f64 {
        TIMESTEP
    }
    fn max_episode_steps(&self) -> usize {
        TIME_LIMIT
    }
    /// dm_control's rewards: products of tolerances, each in `[0, 1]`.
    fn reward_range(&self) -> Option<(f64, f64)> {
        Some((0.0, 1.0))
    }
    fn elapsed_steps(&self) -> usize {
        self.steps
    }

    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        let (x, th) = match self.task {
            CartpoleTask::Swingup => {
                let x = 0.01 * self.randn();
                (x, std::f64::consts::PI + 0.01 * self.randn())
            }
            CartpoleTask::Balance => {
                let x = self.uniform(-0.1, 0.1);
                (x, self.uniform(-0.034, 0.034))
            }
        };
        let xd = 0.01 * self.randn();
        let thd = 0.01 * self.randn();
        self.state = [x, th, xd, thd];
        self.qacc_warmstart = [0.0; 2];
        self.obs = observe(&self.state);
        self.steps = 0;
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome<'_>, EnvError> {
        check::action(action, 1)?;
        let u = action[0];
        let mut warm = self.qacc_warmstart;
        let next = rk4_step(&self.state, GEAR * u.clamp(-1.0, 1.0), TIMESTEP, &mut warm);
        // `set_state` takes any finite state; one far out of range can overflow in the step:
        // an error that leaves the env as it was, not NaN observations and rewards.
        check::state(&next, 4)?;
        (self.state, self.qacc_warmstart) = (next, warm);
        self.obs = observe(&self.state);
        self.steps += 1;
        Ok(StepOutcome {
            obs: &self.obs,
            reward: reward_from_obs(&self.obs, u),
            terminated: false,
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
        check::state(state, 4)?;
        self.state.copy_from_slice(state);
        self.obs = observe(&self.state);
        Ok(())
    }

    fn solver_state(&self) -> &[f64] {
        &self.qacc_warmstart
    }

    fn set_solver_state(&mut self, solver: &[f64]) -> Result<(), EnvError> {
        check::solver_state(solver, 2)?;
        self.qacc_warmstart.copy_from_slice(solver);
        Ok(())
    }

    fn reward(&self, obs: &[f64], action: &[f64], next_obs: &[f64]) -> Result<f64, EnvError> {
        check::transition(obs, action, next_obs, 5, 1)?;
        let next: &[f64; 5] = next_obs.try_into().expect("length checked");
        Ok(reward_from_obs(next, action[0]))
    }

    fn draw_observation(&self, obs: &[f64]) -> Result<Drawing, EnvError> {
        check::observation(obs, 5)?;
        let (x, cs, sn) = (obs[0], obs[1], obs[2]);
        let mut d = Drawing::new([-2.4, -0.8], [2.4, 1.4]);
        let grey = Color::rgb(120, 120, 120);
        d.line(
            "rail",
            [-SLIDER_RANGE, 0.0],
            [SLIDER_RANGE, 0.0],
            0.01,
            grey,
        );
        d.line(
            "limit_lo",
            [-SLIDER_RANGE, -0.15],
            [-SLIDER_RANGE, 0.15],
            0.02,
            grey,
        );
        d.line(
            "limit_hi",
            [SLIDER_RANGE, -0.15],
            [SLIDER_RANGE, 0.15],
            0.02,
            grey,
        );
        d.rect("cart", [x, 0.0], [0.2, 0.1], 0.0, Color::rgb(200, 120, 50));
        // Pole tip: th > 0 tips towards +x, cos th = 1 upright.
        d.line(
            "pole",
            [x, 0.0],
            [x + sn, cs],
            2.0 * POLE_RADIUS,
            Color::rgb(60, 110, 200),
        );
        Ok(d)
    }

    fn box_clone(&self) -> Box<dyn Env> {
        Box::new(self.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A state and warm start where MuJoCo's solver stops early (stage 2 of an RK4 step in the
    /// cross-check: the cart inside the lower limit, its velocity reversing, warm-started from
    /// the previous step).
    const LIMIT_STATE: [f64; 4] = [
        -1.8761408596953295,
        -3.5109101666380744,
        -0.06058650653006539,
        0.08379665290115254,
    ];
    const LIMIT_WARMSTART: [f64; 2] = [14.892199335478118, 25.314316899118776];

    /// In the slider limit the next step depends on the solver's warm start (at `LIMIT_STATE`):
    /// a copy restored from `state` and `solver_state` continues bit for bit, one with another
    /// warm start does not (which is why checkpoints save both).
    #[test]
    fn state_and_solver_state_restore_a_run_in_the_limit() {
        let (s, ws) = (LIMIT_STATE, LIMIT_WARMSTART);
        let mut env = Cartpole::new(CartpoleTask::Swingup);
        env.reset(Some(3));
        env.set_state(&s).unwrap();
        env.set_solver_state(&ws).unwrap();
        assert_eq!(env.solver_state(), ws);
        let mut cold = env.clone();
        cold.set_solver_state(&[0.0; 2]).unwrap();
        let first = env.step(&[-1.0]).unwrap().obs.to_vec();
        assert_ne!(
            cold.step(&[-1.0]).unwrap().obs,
            first,
            "the warm start matters here"
        );
        let (state, solver) = (env.state().to_vec(), env.solver_state().to_vec());
        let mut restored = Cartpole::new(CartpoleTask::Swingup);
        restored.reset(Some(9));
        restored.set_state(&state).unwrap();
        restored.set_solver_state(&solver).unwrap();
        let actions = [-1.0, -1.0, 1.0, -0.3, 1.0, -1.0, 0.5, -0.2];
        let run = |e: &mut Cartpole| -> Vec<f64> {
            actions
                .iter()
                .flat_map(|&a| e.step(&[a]).unwrap().obs.to_vec())
                .collect()
        };
        assert_eq!(run(&mut restored), run(&mut env), "bit for bit");
        assert!(restored.set_solver_state(&[0.0]).is_err());
        assert!(restored.set_solver_state(&[f64::NAN, 0.0]).is_err());
    }

    #[test]
    fn constants_match_mujoco() {
        assert!((POLE_INERTIA - 0.0094245927672956).abs() < 1e-16);
        assert!((SLIDER_INVWEIGHT0 - 0.9733520544614127).abs() < 1e-15);
        assert!((M11 - 0.03442459).abs() < 1e-8);
    }

    /// At `LIMIT_STATE` and `LIMIT_WARMSTART`, MuJoCo 4.0.1's `qacc` (`mj_forward` with this
    /// `qacc_warmstart`, one iteration) is 7.7e-4 from the exact optimum. The port matches it;
    /// the closed form does not.
    #[test]
    fn limit_solver_stops_where_mujoco_stops() {
        let (s, ws) = (LIMIT_STATE, LIMIT_WARMSTART);
        let mujoco = [12.930720377793929, 22.65752791491127];
        let d = derivative(&s, -GEAR, &ws);
        assert!((d[2] - mujoco[0]).abs() < 1e-12 && (d[3] - mujoco[1]).abs() < 1e-12);
        // The exact optimum from the same state (also what a cold start finds).
        let cold = derivative(&s, -GEAR, &[0.0; 2]);
        assert!((cold[3] - mujoco[1]).abs() > 5e-4, "{cold:?}");
        let (sn, cs) = s[1].sin_cos();
        let det = M00 * M11 - ML * cs * ML * cs;
        let f0 = -GEAR - SLIDER_DAMPING * s[2] + ML * sn * s[3] * s[3];
        let f1 = POLE_MASS * GRAVITY * POLE_COM * sn - HINGE_DAMPING * s[3];
        let (i00, i01) = (M11 / det, -ML * cs / det);
        let fc = SLIDER_LIMIT.force(s[0], s[2], i00 * f0 + i01 * f1, i00);
        let exact = i01 * f0 + M00 / det * f1 + i01 * fc;
        assert!((exact - cold[3]).abs() < 1e-12, "{exact} vs {}", cold[3]);
    }

    #[test]
    fn bad_input_leaves_env_unchanged() {
        let mut env = Cartpole::new(CartpoleTask::Swingup);
        let before = env.state().to_vec();
        assert!(matches!(
            env.step(&[0.1, 0.2]),
            Err(EnvError::ActionLength { .. })
        ));
        assert!(matches!(
            env.step(&[f64::NAN]),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(matches!(
            env.set_state(&[0.0; 3]),
            Err(EnvError::StateLength { .. })
        ));
        assert_eq!(env.state(), &before[..]);
        assert_eq!(env.elapsed_steps(), 0);
        // A finite state whose step overflows: refused, the env unchanged.
        env.set_state(&[1e300; 4]).unwrap();
        assert!(matches!(
            env.step(&[0.0]),
            Err(EnvError::NonFiniteState { .. })
        ));
        assert_eq!(env.state(), &[1e300; 4]);
        assert_eq!(env.elapsed_steps(), 0);
    }

    #[test]
    fn clipping_and_raw_action_reward() {
        let mut a = Cartpole::new(CartpoleTask::Balance);
        let mut b = a.clone();
        let ra = a.step(&[1.0]).unwrap().reward;
        let rb = b.step(&[3.0]).unwrap().reward;
        assert_eq!(a.state(), b.state(), "force clipped to the ctrlrange");
        // small_control uses the raw action: 1 - 1^2 = 0 and 1 - 9 < 0 -> both 0, same reward.
        assert_eq!(ra, rb);
        let mut c = Cartpole::new(CartpoleTask::Balance);
        let rc = c.step(&[0.5]).unwrap().reward;
        assert!(rc > ra);
    }
}
