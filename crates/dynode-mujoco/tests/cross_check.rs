//! The pure-Rust cartpole and reacher of dynode-envs against MuJoCo itself running dm_control's
//! cartpole.xml and reacher.xml (through the generic XML env), from random states (inside and
//! beyond the joint limits) with random actions (inside and beyond the control range).

mod common;

use dynode_envs::Env;
use dynode_mujoco::{MujocoEnv, Object, XmlEnvConfig, locate};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Max abs deviation allowed over `STEPS` control steps from a random state. docs/envs.md reports
/// ~1e-12 per step; from arbitrary states (fast spins) errors grow with the steps: 1e-9 over 25
/// steps (measured maxima are printed and in docs/results.md).
const TOL: f64 = 1e-9;
const STATES: usize = 40;
const STEPS: usize = 25;

fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn mujoco_env(xml: &str) -> MujocoEnv {
    MujocoEnv::from_xml(
        &locate::suite_xml(xml).unwrap(),
        XmlEnvConfig {
            name: xml.into(),
            ..XmlEnvConfig::default()
        },
    )
    .unwrap()
}

#[test]
fn cartpole_matches_mujoco() {
    if !common::mujoco_available("cartpole_matches_mujoco") {
        return;
    }
    let mut mj = mujoco_env("cartpole.xml");
    assert_eq!(mj.sim().sizes().nq, 2);
    assert!(mj.sim().is_rk4());
    let mut rs = dynode_envs::make("cartpole-swingup").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let (mut worst, mut worst_limit): (f64, f64) = (0.0, 0.0);
    let mut limit_trajectories = 0;
    for _ in 0..STATES {
        // (x, th, xd, thd): the cart sometimes starts beyond the slider limit (1.8).
        let s = [
            rng.random_range(-2.0..2.0),
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            rng.random_range(-3.0..3.0),
            rng.random_range(-6.0..6.0),
        ];
        rs.set_state(&s).unwrap();
        mj.set_state(&s).unwrap();
        assert!(max_abs(mj.state(), &s) == 0.0);
        let (mut dev, mut in_limit): (f64, bool) = (0.0, s[0].abs() > 1.8);
        for _ in 0..STEPS {
            let a = [rng.random_range(-1.5..1.5)];
            rs.step(&a).unwrap();
            mj.step(&a).unwrap();
            dev = dev.max(max_abs(rs.state(), mj.state()));
            in_limit |= mj.state()[0].abs() > 1.8;
        }
        if in_limit {
            limit_trajectories += 1;
            worst_limit = worst_limit.max(dev);
        } else {
            worst = worst.max(dev);
        }
    }
    println!(
        "cartpole: max |state(rust) - state(mujoco)| = {worst:.3e} off the slider limit, \
         {worst_limit:.3e} in {limit_trajectories} trajectories entering it"
    );
    assert!((2..STATES).contains(&limit_trajectories));
    assert!(worst <= TOL, "cartpole deviates by {worst:e}");
    // Same tolerance in the limit: dynode-envs ports MuJoCo's Newton solver, warmstart included
    // (measured 1.3e-15; the closed-form limit force it replaced was off by 2.5e-6 in one step).
    assert!(worst_limit <= TOL, "cartpole in the limit: {worst_limit:e}");
}

#[test]
fn reacher_matches_mujoco() {
    if !common::mujoco_available("reacher_matches_mujoco") {
        return;
    }
    let mut mj = mujoco_env("reacher.xml");
    let finger = mj.sim().id(Object::Geom, "finger").unwrap();
    let mut rs = dynode_envs::make("reacher-easy").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut worst, mut worst_finger): (f64, f64) = (0.0, 0.0);
    let wrist = dynode_envs::reacher::WRIST_RANGE;
    for _ in 0..STATES {
        // (q1, q2, qd1, qd2, target); the wrist sometimes starts beyond its limit.
        let q = [
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            rng.random_range(-1.1 * wrist..1.1 * wrist),
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
        ];
        rs.set_state(&[q[0], q[1], q[2], q[3], 0.1, 0.0]).unwrap();
        mj.set_state(&q).unwrap();
        for _ in 0..STEPS {
            let a = [rng.random_range(-1.5..1.5), rng.random_range(-1.5..1.5)];
            rs.step(&a).unwrap();
            mj.step(&a).unwrap();
            worst = worst.max(max_abs(&rs.state()[..4], mj.state()));
            let s = rs.state();
            let f = dynode_envs::reacher::finger_position(s[0], s[1]);
            let g = &mj.sim().geom_xpos()[3 * finger..3 * finger + 2];
            worst_finger = worst_finger.max(max_abs(&f, g));
        }
    }
    println!("reacher: max |state dev| = {worst:.3e}, max |finger xy dev| = {worst_finger:.3e}");
    assert!(worst <= TOL, "reacher deviates by {worst:e}");
    assert!(
        worst_finger <= TOL,
        "finger position deviates by {worst_finger:e}"
    );
}
