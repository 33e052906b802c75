//! `dynode reproduce --config X --out D` reports exactly the runs of X: a second config with
//! another protocol in the same `--out` keeps its runs apart (they stay on disk, unreported),
//! table1.md states the protocol the reported runs used, a replaced report file or config.ron is
//! announced, and a figure the new report does not produce (fig2 with one sample size) is
//! removed instead of left stale.

use dynode_tests::{dynode, s, tmp};

/// Two tiny configs, differing in protocol (evaluation steps and sequences) and sample sizes.
fn config(name: &str, samples: &str, sequences: usize, steps: usize) -> String {
    format!(
        r#"(
    name: "{name}",
    tasks: ["mountaincar-continuous"],
    models: [(kind: Nn, hidden: [16, 16], iterations: 20)],
    samples: [{samples}],
    seeds: [0],
    data: (max_len: 100),
    eval: (sequences: {sequences}, steps: {steps}, seed: 5),
    output: (checkpoint_every: 10, log_every: 5, recording: false),
)
"#
    )
}

#[test]
fn reproduce_reports_only_its_configs_runs_and_replaces_stale_outputs() {
    let dir = tmp("reproduce-config");
    let dir = dir.path();
    let out = dir.join("out");
    let (a, b) = (dir.join("a.ron"), dir.join("b.ron"));
    std::fs::write(&a, config("a", "200, 300", 3, 30)).unwrap();
    std::fs::write(&b, config("b", "250", 2, 20)).unwrap();
    let reproduce = |cfg: &std::path::Path| {
        dynode(&[
            "reproduce",
            "table1",
            "--config",
            s(cfg),
            "--out",
            s(&out),
            "--jobs",
            "1",
            "--quiet",
        ])
    };

    reproduce(&a).unwrap();
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(
        table.contains("over 30 steps, 3 held-out sequences"),
        "table1.md must state the protocol used: {table}"
    );
    assert!(
        out.join("fig2.png").exists(),
        "two sample sizes: a Figure 2"
    );

    reproduce(&b).unwrap();
    let table = std::fs::read_to_string(out.join("table1.md")).unwrap();
    assert!(
        table.contains("over 20 steps, 2 held-out sequences") && !table.contains("runs differ"),
        "only config b's runs are reported: {table}"
    );
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 1, "config b has one run: {csv}");
    assert!(
        rows[0].starts_with("mountaincar-continuous,nn,250,0,"),
        "{csv}"
    );
    assert!(
        !out.join("fig2.png").exists(),
        "one sample size: the earlier fig2.png is stale and removed"
    );
    assert!(out.join("fig4.png").exists());
    let fig4 = std::fs::read_to_string(out.join("fig4.md")).unwrap();
    assert!(
        fig4.contains("| task | model | h=1 | h=10 | h=20 |")
            && fig4.contains("| mountaincar-continuous | nn | "),
        "Figure 4's numbers over the runs' 20 steps: {fig4}"
    );
    // Config a's runs stay on disk (nothing is deleted), only unreported.
    assert!(
        out.join("runs/mountaincar-continuous/nn/n200/seed0/summary.json")
            .exists()
    );
    let config = std::fs::read_to_string(out.join("config.ron")).unwrap();
    assert!(config.contains("name: \"b\""), "{config}");
}
