//! The paper's numbers (Martinez Alvarez et al.): Table 1's MPE values and its model columns,
//! which reports print next to ours and which order tasks and models in tables and plots.

/// The paper's Table 1 rows: (samples, paper task label, our task name (`None`: a task we do not
/// have), [NN, DyNODE-Euler, DyNODE-RK4] as (mean, std)).
pub type PaperRow = (usize, &'static str, Option<&'static str>, [(f64, f64); 3]);

/// The paper's Table 1 (mean +- std over 5 seeds), from `shared/docs/method.md`.
pub const PAPER_TABLE1: &[PaperRow] = &[
    (
        200,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.371, 0.065), (0.309, 0.003), (0.293, 0.026)],
    ),
    (
        200,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.074, 0.011), (0.028, 0.007), (0.015, 0.001)],
    ),
    (
        200,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.261, 0.036), (0.249, 0.038), (0.326, 0.061)],
    ),
    (
        200,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.109, 0.015), (0.096, 0.003), (0.094, 0.003)],
    ),
    (
        200,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.301, 0.014), (0.236, 0.014), (0.232, 0.012)],
    ),
    (
        200,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.208, 0.005), (0.170, 0.003), (0.172, 0.002)],
    ),
    (
        500,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.370, 0.043), (0.275, 0.014), (0.278, 0.009)],
    ),
    (
        500,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.047, 0.010), (0.010, 0.004), (0.012, 0.001)],
    ),
    (
        500,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.123, 0.041), (0.143, 0.029), (0.154, 0.028)],
    ),
    (
        500,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.116, 0.027), (0.102, 0.014), (0.089, 0.006)],
    ),
    (
        500,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.239, 0.013), (0.225, 0.013), (0.218, 0.011)],
    ),
    (
        500,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.204, 0.002), (0.167, 0.003), (0.168, 0.002)],
    ),
    (
        3000,
        "CartPole-Swingup",
        Some("cartpole-swingup"),
        [(0.246, 0.013), (0.253, 0.015), (0.272, 0.006)],
    ),
    (
        3000,
        "MountainCar",
        Some("mountaincar-continuous"),
        [(0.021, 0.001), (0.005, 0.001), (0.014, 0.001)],
    ),
    (
        3000,
        "CartPole-Balance",
        Some("cartpole-balance"),
        [(0.060, 0.003), (0.059, 0.005), (0.094, 0.005)],
    ),
    (
        3000,
        "Cheetah-Run",
        Some("cheetah-run"),
        [(0.085, 0.002), (0.085, 0.001), (0.084, 0.003)],
    ),
    (
        3000,
        "Reacher-Easy",
        Some("reacher-easy"),
        [(0.218, 0.006), (0.168, 0.005), (0.182, 0.006)],
    ),
    (
        3000,
        "Walker-Walk",
        Some("walker-walk"),
        [(0.180, 0.002), (0.152, 0.003), (0.163, 0.003)],
    ),
];

/// The paper's three models, in its column order.
pub const PAPER_MODELS: [&str; 3] = ["nn", "dynode-euler", "dynode-rk4"];
