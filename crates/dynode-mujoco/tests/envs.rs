//! The Env-trait contract of the MuJoCo tasks: specs, seeding, clones, state round trips, bad
//! input, truncation, rewards of observations, initial-state procedures, the generic XML env.

mod common;

use dynode_envs::{Env, EnvError};
use dynode_mujoco::{
    CHEETAH_RUN_SPEED, InitialState, MujocoEnv, MujocoError, Object, TASKS, XmlEnvConfig, locate,
    make, walker_reward,
};

#[test]
fn unknown_task_needs_no_mujoco() {
    match make("pendulum") {
        Err(MujocoError::Env(EnvError::UnknownTask { known, .. })) => {
            assert!(known.contains("cheetah-run") && known.contains("walker-walk"))
        }
        Err(other) => panic!("expected UnknownTask, got {other:?}"),
        Ok(_) => panic!("pendulum is not a task"),
    }
}

#[test]
fn missing_mujoco_errors_name_the_fix() {
    let e = MujocoError::LibraryNotFound {
        detail: "nothing".into(),
    };
    assert!(e.to_string().contains("pip install mujoco"), "{e}");
    let e = MujocoError::NoHeaders {
        detail: "nothing".into(),
    };
    assert!(e.to_string().contains("pip install mujoco") && e.to_string().contains("rebuild"));
}

#[test]
fn specs_seeding_clones_and_state_round_trips() {
    if !common::mujoco_available("specs_seeding_clones_and_state_round_trips") {
        return;
    }
    for (name, obs_dim, dt) in [("cheetah-run", 17, 0.01), ("walker-walk", 24, 0.025)] {
        let mut env = make(name).unwrap();
        assert_eq!(env.name(), name);
        assert_eq!(env.observation_spec().dim(), obs_dim);
        assert_eq!(env.observation_spec().names.len(), obs_dim);
        assert_eq!(env.action_spec().dim(), 6);
        assert!(env.action_spec().low.iter().all(|&l| l == -1.0));
        assert!(env.action_spec().high.iter().all(|&h| h == 1.0));
        assert_eq!(env.state_dim(), 18);
        assert!((env.control_timestep() - dt).abs() < 1e-15);
        assert_eq!(env.max_episode_steps(), 1000);
        let info = dynode_mujoco::task_info(name).unwrap();
        assert_eq!(info.state_names.len(), 18);
        assert_eq!(info.observation_spec, *env.observation_spec());

        let a = env.reset(Some(5)).to_vec();
        let b = env.reset(None).to_vec();
        assert_ne!(a, b, "{name}: reset(None) continues the stream");
        assert_eq!(env.reset(Some(5)), &a[..], "{name}: reseeding repeats");
        assert!(!env.draw().shapes.is_empty());

        // A clone continues bit-identically, also after a state round trip.
        let mut c = env.box_clone();
        let s = env.state().to_vec();
        c.set_state(&s).unwrap();
        assert_eq!(c.observation(), env.observation());
        let act = [0.3, -0.5, 1.0, 2.0, -0.1, 0.0];
        for _ in 0..20 {
            let r1 = env.step(&act).unwrap().reward;
            let r2 = c.step(&act).unwrap().reward;
            assert_eq!((env.state(), r1), (c.state(), r2), "{name}");
        }
        // A fresh env restored from state and solver warm start (what a checkpoint saves)
        // continues bit-identically, contacts included.
        for _ in 0..30 {
            env.step(&act).unwrap();
        }
        let (s, ws) = (env.state().to_vec(), env.solver_state().to_vec());
        assert_eq!(ws.len(), 9, "{name}: qacc_warmstart has nv values");
        let mut fresh = make(name).unwrap();
        fresh.reset(Some(11));
        fresh.set_state(&s).unwrap();
        fresh.set_solver_state(&ws).unwrap();
        for k in 0..40 {
            let a = [
                0.9,
                -0.7,
                0.2,
                -1.0,
                0.6,
                if k % 2 == 0 { 1.0 } else { -1.0 },
            ];
            let r1 = env.step(&a).unwrap().reward;
            let r2 = fresh.step(&a).unwrap().reward;
            assert_eq!(
                (env.state(), r1),
                (fresh.state(), r2),
                "{name}: restored, step {k}"
            );
        }
        assert!(fresh.set_solver_state(&[0.0; 2]).is_err());

        // Actions are clipped by MuJoCo to the ctrlrange [-1, 1].
        let mut d = env.box_clone();
        let mut e = env.box_clone();
        d.step(&[1.0; 6]).unwrap();
        e.step(&[7.0; 6]).unwrap();
        assert_eq!(d.state(), e.state(), "{name}: clipping");

        // Bad input is an error and changes nothing.
        let before = (env.state().to_vec(), env.elapsed_steps());
        assert!(matches!(
            env.step(&[0.0; 5]),
            Err(EnvError::ActionLength { .. })
        ));
        let mut bad = [0.0; 6];
        bad[2] = f64::NAN;
        assert!(matches!(
            env.step(&bad),
            Err(EnvError::NonFiniteAction { index: 2, .. })
        ));
        assert!(matches!(
            env.set_state(&[0.0; 3]),
            Err(EnvError::StateLength { .. })
        ));
        let mut bad_state = env.state().to_vec();
        bad_state[4] = f64::INFINITY;
        assert!(matches!(
            env.set_state(&bad_state),
            Err(EnvError::NonFiniteState { index: 4, .. })
        ));
        assert_eq!((env.state().to_vec(), env.elapsed_steps()), before);
    }
}

#[test]
fn rewards_are_functions_of_observations() {
    if !common::mujoco_available("rewards_are_functions_of_observations") {
        return;
    }
    let mut seen_positive = [false; 2];
    for (k, name) in TASKS.iter().enumerate() {
        let mut env = make(name).unwrap();
        let mut rng = 12345u64;
        let mut last = Vec::new();
        for ep in 0..3 {
            let mut obs = env.reset(Some(ep)).to_vec();
            for _ in 0..150 {
                let act: Vec<f64> = (0..6)
                    .map(|_| {
                        rng = rng
                            .wrapping_mul(6364136223846793005)
                            .wrapping_add(1442695040888963407);
                        ((rng >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
                    })
                    .collect();
                let out = env.step(&act).unwrap();
                let (next, r) = (out.obs.to_vec(), out.reward);
                assert!((0.0..=1.0).contains(&r));
                seen_positive[k] |= r > 0.0;
                // step's reward is the reward of the observations, bit for bit.
                assert_eq!(env.reward(&obs, &act, &next).unwrap(), r);
                let mut batch = [0.0; 1];
                env.reward_batch(&obs, &act, &next, &mut batch).unwrap();
                assert_eq!(batch[0], r);
                obs = next;
            }
            last = obs;
        }
        assert!(env.reward(&[0.0; 3], &[0.0; 6], &last).is_err());
    }
    assert_eq!(seen_positive, [true, true], "rewards are not all zero");
}

#[test]
fn rewards_of_observations_match_dm_control_physics_rewards() {
    if !common::mujoco_available("rewards_of_observations_match_dm_control_physics_rewards") {
        return;
    }
    // dm_control computes the rewards from the simulation (sensor `torso_subtreelinvel`, torso
    // xpos z and xmat zz); the observation-based rewards reconstruct that state. Agreement to
    // rounding (the reconstruction goes through atan2 for walker).
    for name in TASKS {
        let mut env = match *name {
            "cheetah-run" => MujocoEnv::cheetah_run().unwrap(),
            _ => MujocoEnv::walker_walk().unwrap(),
        };
        let torso = env.sim().id(Object::Body, "torso").unwrap();
        let mut worst: f64 = 0.0;
        for ep in 0..3 {
            env.reset(Some(10 + ep));
            for t in 0..200 {
                let act: Vec<f64> = (0..6).map(|i| ((t * 7 + i * 3) as f64).sin()).collect();
                let r = env.step(&act).unwrap().reward;
                let sim = env.sim();
                let vx = sim.sensordata()[0];
                assert_eq!(vx, sim.subtree_linvel()[3 * torso]);
                let physics = if *name == "cheetah-run" {
                    dynode_envs::dmc::tolerance(
                        vx,
                        CHEETAH_RUN_SPEED,
                        f64::INFINITY,
                        CHEETAH_RUN_SPEED,
                        dynode_envs::dmc::Sigmoid::Linear,
                        0.0,
                    )
                } else {
                    let zz = sim.xmat()[9 * torso + 8];
                    assert_eq!(zz, sim.xmat()[9 * torso], "walker torso zz == xx");
                    walker_reward(sim.xpos()[3 * torso + 2], (1.0 + zz) / 2.0, vx)
                };
                worst = worst.max((physics - r).abs());
            }
        }
        println!("{name}: max |reward(obs) - dm_control physics reward| = {worst:.3e}");
        assert!(worst <= 1e-12, "{name}: {worst:e}");
    }
}

#[test]
fn initial_states_follow_dm_control() {
    if !common::mujoco_available("initial_states_follow_dm_control") {
        return;
    }
    let mut cheetah = MujocoEnv::cheetah_run().unwrap();
    let mut walker = MujocoEnv::walker_walk().unwrap();
    let pi = std::f64::consts::PI;
    let mut rooty_spread = (f64::INFINITY, f64::NEG_INFINITY);
    for seed in 0..30 {
        cheetah.reset(Some(seed));
        // Settled for 200 steps: on the ground, nearly at rest, time reset to 0.
        assert_eq!(cheetah.sim().time(), 0.0);
        let s = cheetah.state();
        assert!(s[1].abs() < 0.5, "rootz {}", s[1]);
        walker.reset(Some(seed));
        let s = walker.state().to_vec();
        assert_eq!((s[0], s[1]), (0.0, 0.0), "root slides not randomised");
        assert!((-pi..=pi).contains(&s[2]));
        rooty_spread = (rooty_spread.0.min(s[2]), rooty_spread.1.max(s[2]));
        for j in 3..9 {
            let jt = walker.sim().joint(j);
            assert!(jt.limited && jt.range[0] <= s[j] && s[j] <= jt.range[1]);
        }
        assert!(s[9..].iter().all(|&v| v == 0.0));
        assert_eq!(walker.observation()[14], walker.sim().xpos()[3 + 2]);
    }
    assert!(
        rooty_spread.0 < -2.0 && rooty_spread.1 > 2.0,
        "{rooty_spread:?}"
    );
}

#[test]
fn truncation_after_1000_steps() {
    if !common::mujoco_available("truncation_after_1000_steps") {
        return;
    }
    let mut env = make("cheetah-run").unwrap();
    env.reset(Some(1));
    for t in 1..=1000 {
        let out = env.step(&[0.0; 6]).unwrap();
        assert!(!out.terminated);
        assert_eq!(out.truncated, t == 1000, "step {t}");
    }
    assert_eq!(env.elapsed_steps(), 1000);
    env.reset(None);
    assert_eq!(env.elapsed_steps(), 0);
}

#[test]
fn generic_xml_env() {
    if !common::mujoco_available("generic_xml_env") {
        return;
    }
    let path = locate::suite_xml("cartpole.xml").unwrap();
    let config = XmlEnvConfig {
        name: "my-cartpole".into(),
        n_sub_steps: 2,
        max_episode_steps: 3,
        init: InitialState::RandomizeJoints,
        reward: Some(std::sync::Arc::new(|_o: &[f64], a: &[f64], n: &[f64]| {
            n[1].cos() - 0.1 * a[0] * a[0]
        })),
    };
    let mut env = MujocoEnv::from_xml(&path, config).unwrap();
    assert_eq!(env.name(), "my-cartpole");
    assert_eq!(env.observation_spec().dim(), 4);
    assert_eq!(env.action_spec().dim(), 1);
    assert!((env.control_timestep() - 0.02).abs() < 1e-15);
    let s0 = env.reset(Some(3)).to_vec();
    assert!(s0[0].abs() <= 1.8 && s0[1].abs() <= std::f64::consts::PI);
    for t in 1..=3 {
        let out = env.step(&[0.5]).unwrap();
        assert!((out.reward - (out.obs[1].cos() - 0.025)).abs() < 1e-15);
        assert_eq!(out.truncated, t == 3);
    }
    // Errors name the file.
    let missing = MujocoEnv::from_xml(
        std::path::Path::new("/nonexistent/model.xml"),
        XmlEnvConfig::default(),
    );
    assert!(matches!(missing, Err(MujocoError::Load { .. })));
    let dir = std::env::temp_dir().join(format!("dynode-mujoco-bad-{}.xml", std::process::id()));
    std::fs::write(
        &dir,
        "<mujoco><worldbody><body><geom type='nonsense'/></body></worldbody></mujoco>",
    )
    .unwrap();
    match MujocoEnv::from_xml(&dir, XmlEnvConfig::default()) {
        Err(MujocoError::Load { message, .. }) => assert!(!message.is_empty()),
        other => panic!("expected a load error, got {other:?}"),
    }
    std::fs::remove_file(&dir).ok();
}
