//! End-to-end runs with small budgets: DyNODE-SAC and MVE-SAC on cartpole-swingup without
//! non-finite values, bitwise determinism, and a resumed run (checkpoint mid-episode,
//! restore on a fresh env, continue) equal to an uninterrupted one bit for bit.

use dynode_autodiff::ParallelPlan;
use dynode_dynamics::{DynamicsError, ModelConfig};
use dynode_rl::{
    ActionScale, Algorithm, Checkpoint, MetricsSink, RewardSource, RlConfig, RlError, Sac,
    SacConfig, Trainer, TwinPolicy, VecSink,
};

/// A small, fast config: networks and model shrunk, every phase (random steps, SAC, model
/// warm-up, value expansion, evaluation) reached within `steps`.
fn small(algorithm: Algorithm, steps: u64) -> RlConfig {
    let mut c = RlConfig::new(algorithm);
    c.seed = 7;
    c.total_steps = steps;
    c.initial_random_steps = 150;
    c.learning_starts = 150;
    c.sac.hidden = vec![32, 32];
    c.sac.batch_size = 32;
    c.eval.every = 200;
    c.eval.episodes = 1;
    c.mve.horizon = 3;
    c.mve.start_step = 200;
    c.model_training.every = 50;
    c.model_training.steps = 5;
    c.model_training.warmup_steps = 20;
    if algorithm.uses_model() {
        let mut m = c.model_config().unwrap();
        m.hidden = vec![32, 32];
        m.batch_size = 16;
        if let dynode_dynamics::ModelKind::DyNode { window, .. } = &mut m.kind {
            *window = 4;
        }
        if let Some(r) = &mut m.reward_head {
            r.hidden = vec![32];
        }
        c.model = Some(m);
    }
    c
}

fn all_finite(sink: &VecSink) {
    for (step, name, v) in &sink.records {
        assert!(v.is_finite(), "{name} at step {step} is {v}");
    }
}

#[test]
fn dynode_sac_runs_end_to_end_on_swingup() {
    let config = small(Algorithm::DynodeSac, 400);
    let env = dynode_envs::make("cartpole-swingup").unwrap();
    let mut trainer = Trainer::new(config, env).unwrap();
    let mut sink = VecSink::new();
    let summary = trainer.train(&mut sink).unwrap();
    assert_eq!(summary.steps, 400);
    assert_eq!(trainer.agent().updates(), 251);
    all_finite(&sink);
    for name in [
        "train/critic_loss",
        "train/actor_loss",
        "train/alpha",
        "train/q",
        "model/loss",
        "model/reward_loss",
        "eval/return",
    ] {
        assert!(sink.last(name).is_some(), "no {name}");
    }
    // Value expansion ran: the critic targets' mean uses (H + 1) x batch rows from step 200.
    assert_eq!(summary.evals.len(), 2);
    assert!(trainer.model().unwrap().iteration() >= 20 + 4 * 5);
}

#[test]
fn mve_sac_with_the_true_reward_runs() {
    let mut config = small(Algorithm::MveSac, 300);
    config.mve.reward = RewardSource::Env;
    let mut m = ModelConfig::nn();
    m.hidden = vec![32, 32];
    m.batch_size = 32;
    config.model = Some(m);
    let env = dynode_envs::make("cartpole-swingup").unwrap();
    let mut sink = VecSink::new();
    let summary = Trainer::new(config, env).unwrap().train(&mut sink).unwrap();
    all_finite(&sink);
    assert!(sink.last("model/reward_loss").is_none());
    assert!(summary.final_eval_return().unwrap().is_finite());
}

/// A learned reward head that cannot reach the env's rewards is refused before anything runs,
/// naming `mve.reward_scale` and the scale that would: mountain car's goal reward of 100 is
/// beyond the reference code's tanh head. With that scale (or the env's reward, or SAC, or a
/// dm_control task) the trainer is built.
#[test]
fn a_learned_reward_that_cannot_reach_the_tasks_rewards_is_refused() {
    let mc = || dynode_envs::make("mountaincar-continuous").unwrap();
    for algorithm in [Algorithm::MveSac, Algorithm::DynodeSac] {
        let config = small(algorithm, 300);
        match Trainer::new(config.clone(), mc()) {
            Err(RlError::Config { field, why }) => {
                assert_eq!(field, "mve.reward_scale");
                assert!(
                    why.contains("[-1, 1]")
                        && why.contains("[-0.1, 100]")
                        && why.contains("at least 100"),
                    "{why}"
                );
            }
            Err(e) => panic!("{algorithm:?}: wrong error {e}"),
            Ok(_) => panic!("{algorithm:?}: accepted"),
        }
        let mut scaled = config.clone();
        scaled.mve.reward_scale = Some(100.0);
        let t = Trainer::new(scaled, mc()).unwrap();
        let head = t.config().model_config().unwrap().reward_head.unwrap();
        assert_eq!(head.range(), (-100.0, 100.0));
        let mut env_reward = config.clone();
        env_reward.mve.reward = RewardSource::Env;
        Trainer::new(env_reward, mc()).unwrap();
        let swingup = dynode_envs::make("cartpole-swingup").unwrap();
        Trainer::new(config, swingup).unwrap();
    }
    Trainer::new(small(Algorithm::Sac, 300), mc()).unwrap();
    let mut bad = small(Algorithm::DynodeSac, 300);
    bad.mve.reward_scale = Some(0.0);
    match Trainer::new(bad, mc()) {
        Err(RlError::Config { field, .. }) => assert_eq!(field, "mve.reward_scale"),
        other => panic!("scale 0: {:?}", other.err()),
    }
}

/// Records only after a given step (the part a resumed run repeats).
struct After(u64, VecSink);
impl MetricsSink for After {
    fn record(&mut self, step: u64, name: &str, value: f64) {
        if step > self.0 {
            self.1.record(step, name, value);
        }
    }
}

fn resume_equals_uninterrupted(config: RlConfig, cut: u64, through_json: bool) {
    let total = config.total_steps;
    let make = || dynode_envs::make("cartpole-swingup").unwrap();
    let mut a = Trainer::new(config.clone(), make()).unwrap();
    let mut sink_a = After(cut, VecSink::new());
    a.run_until(total, &mut sink_a).unwrap();

    let mut b = Trainer::new(config, make()).unwrap();
    b.run_until(cut, &mut VecSink::new()).unwrap();
    let mut ckpt = b.checkpoint();
    drop(b);
    if through_json {
        let text = serde_json::to_string(&ckpt).unwrap();
        let back: Checkpoint = serde_json::from_str(&text).unwrap();
        // serde_json without its `float_roundtrip` feature may round an f64 in the last bit;
        // the shapes and counters must survive exactly.
        assert_eq!(back.step, ckpt.step);
        assert_eq!(back.replay.len(), ckpt.replay.len());
        assert_eq!(back.rngs, ckpt.rngs);
        ckpt = back;
        let mut c = Trainer::from_checkpoint(&ckpt, make()).unwrap();
        c.run_until(total, &mut VecSink::new()).unwrap();
        return;
    }
    let mut c = Trainer::from_checkpoint(&ckpt, make()).unwrap();
    let mut sink_c = After(cut, VecSink::new());
    c.run_until(total, &mut sink_c).unwrap();
    assert!(!sink_a.1.records.is_empty());
    assert_eq!(sink_a.1, sink_c.1, "metrics after the cut differ");
    assert!(a.checkpoint() == c.checkpoint(), "final states differ");
}

#[test]
fn resumed_sac_run_equals_uninterrupted() {
    // Cut at 230: mid-episode, after learning started and after an evaluation.
    resume_equals_uninterrupted(small(Algorithm::Sac, 330), 230, false);
}

#[test]
fn resumed_dynode_sac_run_equals_uninterrupted() {
    resume_equals_uninterrupted(small(Algorithm::DynodeSac, 320), 260, false);
}

/// Held initial random actions: cut inside a held block, resume draws the same actions; and
/// the actions are really held (each block of `repeat` steps repeats one action).
#[test]
fn held_initial_actions_resume_exactly_and_are_held() {
    let mut c = small(Algorithm::Sac, 260);
    c.initial_action_repeat = 25;
    resume_equals_uninterrupted(c.clone(), 137, false);
    c.total_steps = 150;
    let mut t = Trainer::new(c, dynode_envs::make("cartpole-swingup").unwrap()).unwrap();
    t.train(&mut VecSink::new()).unwrap();
    // cartpole's actions are already in [-1, 1]: env actions equal policy actions.
    let scale = ActionScale::new(&[-1.0], &[1.0]).unwrap();
    let data = t.replay().to_dataset(&scale).unwrap();
    let actions: Vec<f64> = data
        .rollouts()
        .iter()
        .flat_map(|r| r.actions.clone())
        .collect();
    assert_eq!(actions.len(), 150);
    for block in actions.chunks(25) {
        assert!(block.iter().all(|&a| a == block[0]), "{block:?}");
    }
    assert!(actions[0] != actions[25]);
    let mut bad = small(Algorithm::Sac, 10);
    bad.initial_action_repeat = 0;
    match Trainer::new(bad, dynode_envs::make("cartpole-swingup").unwrap()) {
        Err(RlError::Config { field, .. }) => assert_eq!(field, "initial_action_repeat"),
        _ => panic!("accepted initial_action_repeat 0"),
    }
}

#[test]
fn checkpoint_survives_json() {
    resume_equals_uninterrupted(small(Algorithm::DynodeSac, 260), 230, true);
}

#[test]
fn same_seed_same_bits() {
    let run = || {
        let env = dynode_envs::make("cartpole-swingup").unwrap();
        let mut t = Trainer::new(small(Algorithm::Sac, 220), env).unwrap();
        let mut sink = VecSink::new();
        t.train(&mut sink).unwrap();
        (sink, t.checkpoint())
    };
    let (s1, c1) = run();
    let (s2, c2) = run();
    assert_eq!(s1, s2);
    assert!(c1 == c2);
}

#[test]
fn bad_input_is_an_error() {
    let mut c = RlConfig::default();
    c.sac.gamma = 1.5;
    let env = dynode_envs::make("cartpole-swingup").unwrap();
    match Trainer::new(c, env) {
        Err(RlError::Config { field, .. }) => assert_eq!(field, "sac.gamma"),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("accepted gamma 1.5"),
    }
    let sac = Sac::new(5, 1, &SacConfig::default(), 0).unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut out = [0.0; 1];
    assert!(sac.act(&[0.0; 4], true, &mut rng, &mut out).is_err());
    // A NaN observation is an error, not a finite action (ReLU would turn NaN into 0).
    let e = sac.act(&[f64::NAN, 0.0, 0.0, 0.0, 0.0], true, &mut rng, &mut out);
    assert!(e.unwrap_err().to_string().contains("observation[0] is NaN"));
    // Sac::new checks its config as the trainer does (hidden [0] panicked, gamma 5 was taken).
    for bad in [
        SacConfig {
            hidden: vec![0],
            ..SacConfig::default()
        },
        SacConfig {
            gamma: 5.0,
            ..SacConfig::default()
        },
        SacConfig {
            init_temperature: -1.0,
            ..SacConfig::default()
        },
    ] {
        assert!(matches!(
            Sac::new(5, 1, &bad, 0),
            Err(RlError::Config { .. })
        ));
    }
    assert!(ActionScale::new(&[], &[]).is_err(), "an empty action spec");
    assert!(sac.act(&[0.0; 5], true, &mut rng, &mut [0.0; 2]).is_err());
    // A checkpoint restores only onto the same task.
    let env = dynode_envs::make("cartpole-swingup").unwrap();
    let t = Trainer::new(small(Algorithm::Sac, 200), env).unwrap();
    let other = dynode_envs::make("cartpole-balance").unwrap();
    assert!(Trainer::from_checkpoint(&t.checkpoint(), other).is_err());
    // Unknown config fields are rejected.
    assert!(serde_json::from_str::<RlConfig>(r#"{"sac": {"tua": 0.1}}"#).is_err());
    let parsed: RlConfig = serde_json::from_str(r#"{"algorithm": "dynode-sac"}"#).unwrap();
    assert_eq!(parsed.algorithm, Algorithm::DynodeSac);
    assert_eq!(parsed.twin, TwinPolicy::Measure);
    let parsed: RlConfig = serde_json::from_str(r#"{"twin": "never"}"#).unwrap();
    assert_eq!(parsed.twin, TwinPolicy::Never);
}

/// `matmul_threads: 2` predicts half of each imagined batch on a twin of the model in a second
/// thread (and splits the large products): the run's bits are those of one thread, whether
/// the twin is forced on, off or decided by timing, and a resumed two-thread run equals the
/// uninterrupted one.
#[test]
fn two_threads_give_the_bits_of_one() {
    // Split every product, whatever this machine's measured plan says, so the split path is
    // what is compared.
    ParallelPlan::install(2, Some(0));
    for algorithm in [Algorithm::MveSac, Algorithm::DynodeSac] {
        let run = |threads: usize, twin: TwinPolicy| {
            let mut c = small(algorithm, 320);
            c.matmul_threads = threads;
            c.twin = twin;
            let env = dynode_envs::make("cartpole-swingup").unwrap();
            let mut t = Trainer::new(c, env).unwrap();
            let plan = t.thread_plan().clone();
            assert_eq!(plan.threads, threads);
            match (threads, twin) {
                (1, _) => assert!(!plan.twin && plan.products.is_none(), "{plan:?}"),
                (_, TwinPolicy::Always) => assert!(plan.twin && plan.twin_secs.is_none()),
                (_, TwinPolicy::Never) => assert!(!plan.twin),
                (_, TwinPolicy::Measure) => {
                    let (alone, split) = plan.twin_secs.expect("the twin timed");
                    assert!(alone > 0.0 && split > 0.0, "{plan:?}");
                    assert_eq!(plan.twin, alone >= 1.1 * split, "{plan:?}");
                }
            }
            let mut sink = VecSink::new();
            t.train(&mut sink).unwrap();
            let mut ckpt = t.checkpoint();
            ckpt.config.matmul_threads = 1;
            ckpt.config.twin = TwinPolicy::Measure;
            (sink, ckpt)
        };
        let (s1, c1) = run(1, TwinPolicy::Measure);
        for twin in [TwinPolicy::Always, TwinPolicy::Never, TwinPolicy::Measure] {
            let (s2, c2) = run(2, twin);
            assert_eq!(s1, s2, "{algorithm:?}, {twin:?}: metrics differ");
            assert!(c1 == c2, "{algorithm:?}, {twin:?}: final states differ");
        }
    }
    let mut c = small(Algorithm::DynodeSac, 320);
    c.matmul_threads = 2;
    c.twin = TwinPolicy::Always;
    resume_equals_uninterrupted(c, 260, false);
}

/// A checkpoint edited by hand (the model's normaliser of the wrong length or with a std of
/// 0, an evaluation without returns or after the checkpoint's step) is refused as corrupt,
/// naming what is wrong: never a panic, never a resumed run with it.
#[test]
fn corrupt_checkpoints_are_refused() {
    let make = || dynode_envs::make("cartpole-swingup").unwrap();
    let mut t = Trainer::new(small(Algorithm::DynodeSac, 210), make()).unwrap();
    t.run_until(201, &mut VecSink::new()).unwrap();
    let good = t.checkpoint();
    assert!(good.model_ready && good.evals.len() == 1);
    good.validate().unwrap();
    Trainer::from_checkpoint(&good, make()).unwrap();
    type Edit = fn(&mut Checkpoint);
    let cases: [(Edit, &str); 5] = [
        (
            |c| c.model.as_mut().unwrap().normalizer.obs_std.truncate(1),
            "model: normalizer.obs_std has 1 values, but the model's obs_dim is 5",
        ),
        (
            |c| c.model.as_mut().unwrap().normalizer.act_std[0] = 0.0,
            "model: normalizer.act_std[0] is 0.0: a std must be finite, at least 1e-8 and at \
             most 1.3407807929942596e154",
        ),
        (
            |c| c.evals[0].returns.clear(),
            "evals[0] (env step 200) has 0 returns, but the run's eval.episodes is 1",
        ),
        (
            |c| c.evals[0].step = 1000,
            "evals[0] is at env step 1000, after the checkpoint's step 201",
        ),
        (
            |c| {
                let mut e = c.evals[0].clone();
                e.step = 100;
                c.evals.push(e);
            },
            "evals[1] is at env step 100, before evals[0]'s 200",
        ),
    ];
    for (edit, want) in cases {
        let mut bad = good.clone();
        edit(&mut bad);
        match Trainer::from_checkpoint(&bad, make()) {
            Err(e @ RlError::CorruptCheckpoint(_)) => {
                assert_eq!(e.to_string(), format!("corrupt checkpoint: {want}"))
            }
            Err(e) => panic!("{want}: wrong error {e}"),
            Ok(_) => panic!("{want}: accepted"),
        }
    }
    // A model trained under another revision of the training rules than this build's: refused
    // when the run is restored, not at its next model round.
    let mut other = good.clone();
    let m = other.model.as_mut().unwrap();
    let current = m.config.training_rules();
    assert_eq!(m.training_rules, Some(current));
    m.training_rules = Some(current + 1);
    match Trainer::from_checkpoint(&other, make()) {
        Err(RlError::Dynamics(DynamicsError::OtherTrainingRules {
            recorded,
            current: c,
        })) => {
            assert_eq!((recorded, c), (current + 1, current))
        }
        Err(e) => panic!("other training rules: wrong error {e}"),
        Ok(_) => panic!("other training rules: accepted"),
    }
}
