//! Value-expansion targets against hand-computed values: the TD-k arithmetic alone, and the
//! whole expansion through a tiny deterministic model and a constant policy and critic.

use dynode_autodiff::Module;
use dynode_dynamics::{
    Dataset, DynamicsModel, ModelCheckpoint, ModelConfig, Normalizer, Result as DynResult,
    TrainMetrics, Windows,
};
use dynode_rl::{
    ActionScale, Batch, CriticTargets, ExpansionBuffers, ImaginedWorld, MveConfig, RewardSource,
    Sac, SacConfig, TdKTerms, expand, td_k_targets,
};

#[test]
fn td_k_targets_by_hand() {
    // H = 2, one sample, gamma 0.5, alpha 0.1.
    let (mut y, mut w) = (Vec::new(), Vec::new());
    let rewards = [1.0, 2.0, 3.0];
    let log_probs = [0.5, -1.0, 2.0]; // states 1, 2, 3
    td_k_targets(
        &TdKTerms {
            horizon: 2,
            batch: 1,
            rewards: &rewards,
            log_probs: &log_probs,
            alive: &[1.0; 3],
            bootstrap_q: &[10.0],
        },
        0.1,
        0.5,
        &mut y,
        &mut w,
    );
    // W3 = 10 - 0.2 = 9.8; y2 = 3 + 0.5 * 9.8 = 7.9; W2 = 7.9 + 0.1 = 8.0;
    // y1 = 2 + 4 = 6; W1 = 6 - 0.05 = 5.95; y0 = 1 + 0.5 * 5.95 = 3.975.
    let want = [3.975, 6.0, 7.9];
    for (got, want) in y.iter().zip(want) {
        assert!((got - want).abs() < 1e-6, "{y:?}");
    }
    assert_eq!(w, vec![1.0; 3]);

    // A real terminal transition: no bootstrap anywhere, imagined rows weighted 0.
    td_k_targets(
        &TdKTerms {
            horizon: 2,
            batch: 1,
            rewards: &rewards,
            log_probs: &log_probs,
            alive: &[0.0; 3],
            bootstrap_q: &[10.0],
        },
        0.1,
        0.5,
        &mut y,
        &mut w,
    );
    assert_eq!(y, vec![1.0, 2.0, 3.0]);
    assert_eq!(w, vec![1.0, 0.0, 0.0]);

    // Imagined termination after step 1 (c_2 = 0): y1 = r1, y0 = r0 + γ (y1 - α lp1).
    td_k_targets(
        &TdKTerms {
            horizon: 2,
            batch: 1,
            rewards: &rewards,
            log_probs: &log_probs,
            alive: &[1.0, 0.0, 0.0],
            bootstrap_q: &[10.0],
        },
        0.1,
        0.5,
        &mut y,
        &mut w,
    );
    assert!((y[1] - 2.0).abs() < 1e-6 && (y[0] - (1.0 + 0.5 * 1.95)).abs() < 1e-6);
    assert_eq!(w, vec![1.0, 1.0, 0.0]);
}

/// `s' = s + a`, reward `r(s, a) = s` (one-dimensional), as a learned reward head.
struct ShiftModel {
    config: ModelConfig,
    norm: Normalizer,
}

impl ShiftModel {
    fn new() -> Self {
        ShiftModel {
            config: ModelConfig::nn(),
            norm: Normalizer::identity(1, 1),
        }
    }
}

/// Expansion of `horizon` steps from the first, rewards from the model's head.
fn learned_mve(horizon: usize) -> MveConfig {
    MveConfig {
        horizon,
        start_step: 0,
        reward: RewardSource::Learned,
        imagined_termination: false,
        reward_scale: None,
    }
}

impl DynamicsModel for ShiftModel {
    fn config(&self) -> &ModelConfig {
        &self.config
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn dt(&self) -> f64 {
        1.0
    }
    fn normalizer(&self) -> &Normalizer {
        &self.norm
    }
    fn fit_normalizer(&mut self, _: &Dataset) -> DynResult<()> {
        Ok(())
    }
    fn train_step(&mut self, _: &Dataset) -> DynResult<TrainMetrics> {
        unreachable!("not trained in this test")
    }
    fn train_on_batch(&mut self, _: &Windows) -> DynResult<TrainMetrics> {
        unreachable!("not trained in this test")
    }
    fn loss_on_batch(&self, _: &Windows) -> DynResult<f64> {
        unreachable!("not trained in this test")
    }
    fn predict(&self, obs: &[f64], actions: &[f64], _batch: usize) -> DynResult<Vec<f64>> {
        Ok(obs.iter().zip(actions).map(|(s, a)| s + a).collect())
    }
    fn rollout(&self, _: &[f64], _: &[f64], _: usize) -> DynResult<Vec<f64>> {
        unreachable!("expand predicts step by step")
    }
    fn predict_reward(&self, obs: &[f64], _: &[f64], _: usize) -> DynResult<Option<Vec<f64>>> {
        Ok(Some(obs.to_vec()))
    }
    fn iteration(&self) -> u64 {
        0
    }
    fn num_parameters(&self) -> usize {
        0
    }
    fn checkpoint(&self) -> ModelCheckpoint {
        unreachable!("not checkpointed in this test")
    }
    fn restore(&mut self, _: &ModelCheckpoint) -> DynResult<()> {
        unreachable!("not checkpointed in this test")
    }
}

#[test]
fn expansion_through_a_deterministic_model_by_hand() {
    // Policy: tanh(0 + e^-10 ε) ≈ 0 (|a| < 1e-3); temperature ~1e-30 (entropy terms vanish);
    // target critics: the constant 5. Model: s' = s + a, reward s.
    let sac_cfg = SacConfig {
        hidden: vec![4],
        init_temperature: 1e-30,
        learn_temperature: false,
        gamma: 0.9,
        ..SacConfig::default()
    };
    let mut sac = Sac::new(1, 1, &sac_cfg, 0).unwrap();
    let tape = sac.tape();
    for p in sac.actor().params() {
        let n = tape.param_value(p).len();
        tape.set_param_value(p, &vec![0.0; n]).unwrap();
    }
    let last = sac.actor().net().layers().last().unwrap().bias;
    tape.set_param_value(last, &[0.0, -20.0]).unwrap();
    let targets = sac.critic().target_params().to_vec();
    for &p in &targets {
        let n = tape.param_value(p).len();
        tape.set_param_value(p, &vec![0.0; n]).unwrap();
    }
    // Each target net ends with a [1, 1] bias: the 2nd and 4th bias of the list.
    for &p in targets.iter().filter(|&&p| tape.param_shape(p) == (1, 1)) {
        tape.set_param_value(p, &[5.0]).unwrap();
    }
    let model = ShiftModel::new();
    let env = dynode_envs::make("cartpole-swingup").unwrap(); // unused: learned rewards
    let cfg = learned_mve(3);
    let batch = Batch {
        size: 1,
        obs: vec![0.5],
        actions: vec![0.25],
        rewards: vec![1.0],
        next_obs: vec![2.0],
        terminated: vec![false],
    };
    let scale = ActionScale::new(&[-1.0], &[1.0]).unwrap();
    let mut out = CriticTargets::default();
    let mut buf = ExpansionBuffers::default();
    let world = ImaginedWorld {
        model: &model,
        twin: None,
        env: env.as_ref(),
        scale: &scale,
    };
    expand(&mut sac, &world, &cfg, &batch, &mut buf, &mut out).unwrap();
    // States s1 = s2 = s3 = s4 = 2, rewards r1..r3 = 2, bootstrap 5, gamma 0.9:
    // y3 = 2 + 4.5 = 6.5; y2 = 2 + 0.9 * 6.5 = 7.85; y1 = 2 + 0.9 * 7.85 = 9.065;
    // y0 = 1 + 0.9 * 9.065 = 9.1585.
    let want = [9.1585, 9.065, 7.85, 6.5];
    assert_eq!(out.rows, 4);
    for (got, want) in out.targets.iter().zip(want) {
        // |a| <= tanh(e^-10 |ε|) moves the states by < 3e-4 per step (f32 targets of order 10).
        assert!((*got as f64 - want).abs() < 2e-3, "{:?}", out.targets);
    }
    assert_eq!(out.obs[0], 0.5);
    assert_eq!(out.actions[0], 0.25);
    for k in 1..4 {
        assert!((out.obs[k] - 2.0).abs() < 1e-2, "{:?}", out.obs);
        assert!(out.actions[k].abs() < 1e-3);
    }
    assert_eq!(out.weights, vec![1.0; 4]);
}

#[test]
#[should_panic(expected = "td_k_targets: horizon 2 and batch 1 need 3 rewards")]
fn td_k_targets_names_the_sizes_it_needs() {
    let (mut y, mut w) = (Vec::new(), Vec::new());
    td_k_targets(
        &TdKTerms {
            horizon: 2,
            batch: 1,
            rewards: &[1.0, 2.0],
            log_probs: &[0.0; 3],
            alive: &[1.0; 3],
            bootstrap_q: &[10.0],
        },
        0.1,
        0.5,
        &mut y,
        &mut w,
    );
}

#[test]
fn sample_policy_and_target_q_refuse_wrong_lengths() {
    let cfg = SacConfig {
        hidden: vec![4],
        ..SacConfig::default()
    };
    let mut sac = Sac::new(3, 2, &cfg, 0).unwrap();
    let (mut actions, mut log_probs, mut q) = (Vec::new(), Vec::new(), Vec::new());
    let err = sac
        .sample_policy(&[0.0; 5], 2, &mut actions, &mut log_probs)
        .unwrap_err();
    assert!(
        matches!(&err, dynode_rl::RlError::Input(m) if m.contains("5 values") && m.contains("needs 6")),
        "{err}"
    );
    let err = sac.target_q(&[0.0; 6], &[0.0; 3], 2, &mut q).unwrap_err();
    assert!(
        matches!(&err, dynode_rl::RlError::Input(m) if m.contains("`actions` has 3 values") && m.contains("needs 4")),
        "{err}"
    );
    let err = sac.target_q(&[0.0; 7], &[0.0; 4], 2, &mut q).unwrap_err();
    assert!(
        matches!(&err, dynode_rl::RlError::Input(m) if m.contains("`obs` has 7 values")),
        "{err}"
    );
    // The right lengths still work.
    sac.sample_policy(&[0.0; 6], 2, &mut actions, &mut log_probs)
        .unwrap();
    assert_eq!((actions.len(), log_probs.len()), (4, 2));
    sac.target_q(&[0.0; 6], &actions, 2, &mut q).unwrap();
    assert_eq!(q.len(), 2);
}

#[test]
fn expand_refuses_an_inconsistent_batch_or_scale() {
    let cfg = SacConfig {
        hidden: vec![4],
        ..SacConfig::default()
    };
    let mut sac = Sac::new(1, 1, &cfg, 0).unwrap();
    let model = ShiftModel::new();
    let env = dynode_envs::make("cartpole-swingup").unwrap();
    let mve = learned_mve(2);
    // Two transitions but one `terminated` flag.
    let batch = Batch {
        size: 2,
        obs: vec![0.5, 0.5],
        actions: vec![0.25, 0.25],
        rewards: vec![1.0, 1.0],
        next_obs: vec![2.0, 2.0],
        terminated: vec![false],
    };
    let scale = ActionScale::new(&[-1.0], &[1.0]).unwrap();
    let (mut buf, mut out) = (ExpansionBuffers::default(), CriticTargets::default());
    let world = ImaginedWorld {
        model: &model,
        twin: None,
        env: env.as_ref(),
        scale: &scale,
    };
    let err = expand(&mut sac, &world, &mve, &batch, &mut buf, &mut out).unwrap_err();
    assert!(
        matches!(&err, dynode_rl::RlError::Input(m) if m.contains("expand: batch of 2")),
        "{err}"
    );
    let wide = ActionScale::new(&[-1.0, -1.0], &[1.0, 1.0]).unwrap();
    let world = ImaginedWorld {
        scale: &wide,
        ..world
    };
    let batch = Batch {
        terminated: vec![false, false],
        ..batch
    };
    let err = expand(&mut sac, &world, &mve, &batch, &mut buf, &mut out).unwrap_err();
    assert!(
        matches!(&err, dynode_rl::RlError::Input(m) if m.contains("action scale of width 2")),
        "{err}"
    );
}
