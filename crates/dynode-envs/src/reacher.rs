//! dm_control's reacher (tasks `easy` and `hard`, which differ only in the target size): a planar
//! two-link arm, integrated with MuJoCo's semi-implicit Euler at 0.02 s with implicit joint damping
//! ("eulerdamp") and a soft wrist limit.
//!
//! Physics state (6): `[q1, q2, qd1, qd2, target_x, target_y]` (shoulder and wrist angles, not
//! wrapped, their velocities, and the target position, which is part of the state so a full state
//! can be restored).
//! Observation (6): `[q1, q2, to_target_x, to_target_y, qd1, qd2]` (dm_control's `position`,
//! `to_target = target - finger`, `velocity`).
//! Action (2): shoulder and wrist motor commands in `[-1, 1]`; torque `0.05 clip(u, -1, 1)`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::check;
use crate::dmc::SoftLimit;
use crate::draw::{Color, Drawing};
use crate::env::{BoxSpec, Env, EnvError, StepOutcome};

/// Physics (= control) timestep.
pub const TIMESTEP: f64 = 0.02;
/// dm_control's episode length in control steps.
pub const TIME_LIMIT: usize = 1000;
/// Target radius of `reacher-easy`.
pub const TARGET_SIZE_EASY: f64 = 0.05;
/// Target radius of `reacher-hard`.
pub const TARGET_SIZE_HARD: f64 = 0.015;
/// Wrist range: +-160 degrees (MuJoCo's value in radians).
pub const WRIST_RANGE: f64 = 2.792526803190927;
/// Finger radius (the reward counts the finger as touching when within target + finger radius).
pub const FINGER_RADIUS: f64 = 0.01;
/// Length of each link (shoulder to wrist, wrist to finger).
pub const LINK: f64 = 0.12;

const DAMPING: f64 = 0.01;
const GEAR: f64 = 0.05;
const DENSITY: f64 = 1000.0;
const RADIUS: f64 = 0.01;
const PI: f64 = std::f64::consts::PI;

/// `(mass, transverse inertia about the centre)` of a capsule of radius 0.01 and length `len`
/// (MuJoCo's formula: a cylinder and two hemispheres).
const fn capsule(len: f64) -> (f64, f64) {
    let ms = DENSITY * 4.0 * PI * RADIUS * RADIUS * RADIUS / 3.0;
    let mc = DENSITY * PI * RADIUS * RADIUS * len;
    let i = mc * (3.0 * RADIUS * RADIUS + len * len) / 12.0
        + ms * (2.0 * RADIUS * RADIUS / 5.0 + len * len / 4.0 + 3.0 * len * RADIUS / 8.0);
    (ms + mc, i)
}
const ARM: (f64, f64) = capsule(0.12);
const HAND: (f64, f64) = capsule(0.1);
const FINGER_MASS: f64 = DENSITY * 4.0 * PI * RADIUS * RADIUS * RADIUS / 3.0;
const FINGER_INERTIA: f64 = 0.4 * FINGER_MASS * RADIUS * RADIUS;
/// Mass-matrix coefficients: `M = [[a1 + a2 + 2 a3 c2, a2 + a3 c2], [a2 + a3 c2, a2]]`.
const A1: f64 = ARM.1 + ARM.0 * 0.06 * 0.06 + (HAND.0 + FINGER_MASS) * LINK * LINK;
const A2: f64 = HAND.1 + HAND.0 * 0.05 * 0.05 + FINGER_INERTIA + FINGER_MASS * LINK * LINK;
const A3: f64 = LINK * (HAND.0 * 0.05 + FINGER_MASS * LINK);
/// `dof_invweight0` of the wrist: `(M^-1)_11` at `q2 = 0`.
const WRIST_INVWEIGHT0: f64 =
    (A1 + A2 + 2.0 * A3) / ((A1 + A2 + 2.0 * A3) * A2 - (A2 + A3) * (A2 + A3));
/// solref timeconst 0.02, clamped by MuJoCo to twice the timestep.
const WRIST_LIMIT: SoftLimit =
    SoftLimit::new(-WRIST_RANGE, WRIST_RANGE, 2.0 * TIMESTEP, WRIST_INVWEIGHT0);

/// One physics step of `[q1, q2, qd1, qd2]` under torques `tau` (already clipped and geared).
#[inline]
pub(crate) fn euler_step(s: &[f64; 4], tau: [f64; 2], h: f64) -> [f64; 4] {
    let [q1, q2, qd1, qd2] = *s;
    let (sn, cs) = q2.sin_cos();
    let m00 = A1 + A2 + 2.0 * A3 * cs;
    let m01 = A2 + A3 * cs;
    let m11 = A2;
    let f0 = tau[0] + A3 * sn * (2.0 * qd1 * qd2 + qd2 * qd2) - DAMPING * qd1;
    let mut f1 = tau[1] - A3 * sn * qd1 * qd1 - DAMPING * qd2;
    // Wrist limit, computed by MuJoCo's constraint solver with the plain mass matrix.
    if q2.abs() > WRIST_RANGE {
        let det = m00 * m11 - m01 * m01;
        let (i01, i11) = (-m01 / det, m00 / det);
        let a0 = i01 * f0 + i11 * f1;
        f1 += WRIST_LIMIT.force(q2, qd2, a0, i11);
    }
    // Implicit damping: (M + h D) qdd = f.
    let (h00, h11) = (m00 + h * DAMPING, m11 + h * DAMPING);
    let det = h00 * h11 - m01 * m01;
    let qdd1 = (h11 * f0 - m01 * f1) / det;
    let qdd2 = (h00 * f1 - m01 * f0) / det;
    let (v1, v2) = (qd1 + h * qdd1, qd2 + h * qdd2);
    [q1 + h * v1, q2 + h * v2, v1, v2]
}

/// The finger position for joint angles `(q1, q2)`.
#[inline]
pub fn finger_position(q1: f64, q2: f64) -> [f64; 2] {
    let (s1, c1) = q1.sin_cos();
    let (s12, c12) = (q1 + q2).sin_cos();
    [LINK * c1 + LINK * c12, LINK * s1 + LINK * s12]
}

/// The sparse reacher reward from the next observation: 1 when the finger touches the target
/// (distance <= `target_size` + finger radius), else 0.
#[inline]
pub fn reward_from_obs(next_obs: &[f64; 6], target_size: f64) -> f64 {
    let dist = (next_obs[2] * next_obs[2] + next_obs[3] * next_obs[3]).sqrt();
    if dist <= target_size + FINGER_RADIUS {
        1.0
    } else {
        0.0
    }
}

/// The reacher environment.
#[derive(Debug, Clone)]
pub struct Reacher {
    name: &'static str,
    target_size: f64,
    state: [f64; 6],
    obs: [f64; 6],
    steps: usize,
    rng: ChaCha8Rng,
    obs_spec: BoxSpec,
    act_spec: BoxSpec,
}

impl Reacher {
    /// `reacher-easy` (target radius 0.05).
    pub fn easy() -> Self {
        Self::new("reacher-easy", TARGET_SIZE_EASY)
    }

    /// `reacher-hard` (target radius 0.015).
    pub fn hard() -> Self {
        Self::new("reacher-hard", TARGET_SIZE_HARD)
    }

    fn new(name: &'static str, target_size: f64) -> Self {
        let inf = f64::INFINITY;
        let mut env = Self {
            name,
            target_size,
            state: [0.0; 6],
            obs: [0.0; 6],
            steps: 0,
            rng: ChaCha8Rng::seed_from_u64(0),
            obs_spec: BoxSpec::new(
                &[-inf; 6],
                &[inf; 6],
                &[
                    "shoulder",
                    "wrist",
                    "to_target_x",
                    "to_target_y",
                    "shoulder_vel",
                    "wrist_vel",
                ],
            ),
            act_spec: BoxSpec::new(
                &[-1.0, -1.0],
                &[1.0, 1.0],
                &["shoulder_motor", "wrist_motor"],
            ),
        };
        env.reset(Some(0));
        env
    }

    /// The target radius.
    pub fn target_size(&self) -> f64 {
        self.target_size
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.random::<f64>()
    }

    fn observe(&mut self) {
        let [q1, q2, qd1, qd2, tx, ty] = self.state;
        let f = finger_position(q1, q2);
        self.obs = [q1, q2, tx - f[0], ty - f[1], qd1, qd2];
    }
}

impl Env for Reacher {
    fn name(&self) -> &str {
        self.name
    }
    fn observation_spec(&self) -> &BoxSpec {
        &self.obs_spec
    }
    fn action_spec(&self) -> &BoxSpec {
        &self.act_spec
    }
    fn state_dim(&self) -> usize {
        6
    }
    fn control_timestep(&self) -> f64 {
        TIMESTEP
    }
    fn max_episode_steps(&self) -> usize {
        TIME_LIMIT
    }
    /// dm_control's reward: a tolerance, in `[0, 1]`.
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
        // dm_control's draw order: joints, then the target's angle and radius.
        let q1 = self.uniform(-PI, PI);
        let q2 = self.uniform(-WRIST_RANGE, WRIST_RANGE);
        let angle = self.uniform(0.0, 2.0 * PI);
        let radius = self.uniform(0.05, 0.20);
        let (sa, ca) = angle.sin_cos();
        self.state = [q1, q2, 0.0, 0.0, radius * sa, radius * ca];
        self.observe();
        self.steps = 0;
        &self.obs
    }

    fn step(&mut self, action: &[f64]) -> Result<StepOutcome<'_>, EnvError> {
        check::action(action, 2)?;
        let tau = [
            GEAR * action[0].clamp(-1.0, 1.0),
            GEAR * action[1].clamp(-1.0, 1.0),
        ];
        let q = [self.state[0], self.state[1], self.state[2], self.state[3]];
        let n = euler_step(&q, tau, TIMESTEP);
        // A far out-of-range state (set_state takes any finite one) can overflow: refused,
        // the env unchanged.
        check::state(&n, 4)?;
        self.state[..4].copy_from_slice(&n);
        self.observe();
        self.steps += 1;
        Ok(StepOutcome {
            obs: &self.obs,
            reward: reward_from_obs(&self.obs, self.target_size),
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
        check::state(state, 6)?;
        self.state.copy_from_slice(state);
        self.observe();
        Ok(())
    }

    fn reward(&self, obs: &[f64], action: &[f64], next_obs: &[f64]) -> Result<f64, EnvError> {
        check::transition(obs, action, next_obs, 6, 2)?;
        let next: &[f64; 6] = next_obs.try_into().expect("length checked");
        Ok(reward_from_obs(next, self.target_size))
    }

    fn draw_observation(&self, obs: &[f64]) -> Result<Drawing, EnvError> {
        check::observation(obs, 6)?;
        let (q1, q2) = (obs[0], obs[1]);
        let f = finger_position(q1, q2);
        let target = [obs[2] + f[0], obs[3] + f[1]];
        let wrist = [LINK * q1.cos(), LINK * q1.sin()];
        let hand_end = [
            wrist[0] + 0.1 * (q1 + q2).cos(),
            wrist[1] + 0.1 * (q1 + q2).sin(),
        ];
        let mut d = Drawing::new([-0.3, -0.3], [0.3, 0.3]);
        d.rect(
            "arena",
            [0.0, 0.0],
            [0.3, 0.3],
            0.0,
            Color::rgb(235, 235, 235),
        );
        d.circle("target", target, self.target_size, Color::rgb(220, 60, 60));
        d.line(
            "arm",
            [0.0, 0.0],
            wrist,
            2.0 * RADIUS,
            Color::rgb(60, 110, 200),
        );
        d.line(
            "hand",
            wrist,
            hand_end,
            2.0 * RADIUS,
            Color::rgb(60, 110, 200),
        );
        d.circle("finger", f, FINGER_RADIUS, Color::rgb(240, 170, 40));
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
    fn constants_match_mujoco() {
        assert!((A1 - 7.871365113e-4).abs() < 1e-13);
        assert!((A2 - 1.886735828e-4).abs() < 1e-13);
        assert!((A3 - 2.739468794e-4).abs() < 1e-13);
        assert!((WRIST_INVWEIGHT0 - 20740.54873181604).abs() < 1e-9);
    }

    #[test]
    fn hard_only_changes_the_target_size() {
        let mut e = Reacher::easy();
        let mut h = Reacher::hard();
        e.reset(Some(3));
        h.reset(Some(3));
        assert_eq!(e.state(), h.state());
        e.step(&[0.3, -0.2]).unwrap();
        h.step(&[0.3, -0.2]).unwrap();
        assert_eq!(e.state(), h.state());
        // A finger 0.03 from the target: a hit for easy (0.06), a miss for hard (0.025).
        let obs = [0.0, 0.0, 0.03, 0.0, 0.0, 0.0];
        assert_eq!(e.reward(&obs, &[0.0, 0.0], &obs).unwrap(), 1.0);
        assert_eq!(h.reward(&obs, &[0.0, 0.0], &obs).unwrap(), 0.0);
    }

    #[test]
    fn a_step_that_overflows_is_refused_and_changes_nothing() {
        let mut e = Reacher::easy();
        e.reset(Some(1));
        let mut s = e.state().to_vec();
        s[2] = 1e300;
        s[3] = -1e300;
        e.set_state(&s).unwrap();
        assert!(matches!(
            e.step(&[1.0, 1.0]),
            Err(EnvError::NonFiniteState { .. })
        ));
        assert_eq!(e.state(), &s[..]);
    }
}
