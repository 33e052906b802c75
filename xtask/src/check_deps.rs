//! `cargo xtask check-deps`: enforce the dependency direction between the workspace crates.
//!
//! The table below is the single source of truth for the invariants listed in
//! docs/architecture.md. A new workspace crate must be added to it, or the check fails.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde_json::Value;

/// Workspace crates each crate may depend on (any dependency kind), and external crates it must not.
struct Rule {
    krate: &'static str,
    allowed_workspace: &'static [&'static str],
    forbidden_external: &'static [&'static str],
}

/// Crates that only the experiments layer may use: IO, CLI, logging and plotting.
const APP_ONLY: &[&str] = &["rerun", "clap", "ron", "plotters", "indicatif", "anyhow"];

const RULES: &[Rule] = &[
    Rule {
        krate: "dynode-autodiff",
        allowed_workspace: &[],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-ode",
        allowed_workspace: &["dynode-autodiff"],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-envs",
        allowed_workspace: &[],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-mujoco",
        allowed_workspace: &["dynode-envs"],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-dynamics",
        allowed_workspace: &["dynode-autodiff", "dynode-ode"],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-rl",
        allowed_workspace: &["dynode-autodiff", "dynode-dynamics", "dynode-envs"],
        forbidden_external: APP_ONLY,
    },
    Rule {
        krate: "dynode-experiments",
        allowed_workspace: &[
            "dynode-autodiff",
            "dynode-ode",
            "dynode-envs",
            "dynode-mujoco",
            "dynode-dynamics",
            "dynode-rl",
        ],
        forbidden_external: &[],
    },
    Rule {
        krate: "dynode-tests",
        allowed_workspace: &["*"],
        forbidden_external: &[],
    },
    Rule {
        krate: "xtask",
        allowed_workspace: &["*"],
        forbidden_external: &[],
    },
];

pub fn run(root: &Path) -> Result<()> {
    let output = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root)
        .output()
        .context("running `cargo metadata`")?;
    if !output.status.success() {
        bail!(
            "`cargo metadata` failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let metadata: Value =
        serde_json::from_slice(&output.stdout).context("parsing `cargo metadata` output")?;
    let violations = violations(&metadata)?;
    if violations.is_empty() {
        println!("check-deps: dependency invariants hold");
        Ok(())
    } else {
        for v in &violations {
            eprintln!("check-deps: {v}");
        }
        bail!("{} dependency invariant violation(s)", violations.len())
    }
}

/// Every rule broken by the workspace described by `metadata` (cargo metadata JSON).
fn violations(metadata: &Value) -> Result<Vec<String>> {
    let packages = metadata["packages"]
        .as_array()
        .context("cargo metadata has no `packages` array")?;
    let workspace: Vec<&str> = packages.iter().filter_map(|p| p["name"].as_str()).collect();
    let mut out = Vec::new();
    for package in packages {
        let name = package["name"].as_str().unwrap_or_default();
        let Some(rule) = RULES.iter().find(|r| r.krate == name) else {
            out.push(format!(
                "workspace crate `{name}` has no rule: add it to xtask/src/check_deps.rs and docs/architecture.md"
            ));
            continue;
        };
        for dep in package["dependencies"].as_array().into_iter().flatten() {
            let dep_name = dep["name"].as_str().unwrap_or_default();
            let kind = dep["kind"].as_str().unwrap_or("normal");
            if workspace.contains(&dep_name) {
                let allowed = rule.allowed_workspace.contains(&"*")
                    || rule.allowed_workspace.contains(&dep_name);
                if !allowed {
                    out.push(format!(
                        "`{name}` must not depend on `{dep_name}` ({kind} dependency); allowed: {:?}",
                        rule.allowed_workspace
                    ));
                }
            } else if rule.forbidden_external.contains(&dep_name) {
                out.push(format!(
                    "`{name}` must not depend on `{dep_name}` ({kind} dependency): IO, CLI and logging belong to dynode-experiments"
                ));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metadata(pkgs: &[(&str, &[&str])]) -> Value {
        let packages: Vec<Value> = pkgs
            .iter()
            .map(|(name, deps)| {
                let deps: Vec<Value> = deps
                    .iter()
                    .map(|d| serde_json::json!({"name": d, "kind": null}))
                    .collect();
                serde_json::json!({"name": name, "dependencies": deps})
            })
            .collect();
        serde_json::json!({ "packages": packages })
    }

    #[test]
    fn allowed_graph_passes() {
        let m = metadata(&[
            ("dynode-autodiff", &["faer"]),
            ("dynode-ode", &["dynode-autodiff"]),
            ("dynode-envs", &["rand"]),
        ]);
        assert!(violations(&m).unwrap().is_empty());
    }

    #[test]
    fn upward_dependency_is_reported() {
        let m = metadata(&[
            ("dynode-autodiff", &["dynode-ode"]),
            ("dynode-ode", &["dynode-autodiff"]),
        ]);
        let v = violations(&m).unwrap();
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].contains("`dynode-autodiff` must not depend on `dynode-ode`"));
    }

    #[test]
    fn logging_in_a_library_is_reported() {
        let m = metadata(&[("dynode-rl", &["rerun"])]);
        assert_eq!(violations(&m).unwrap().len(), 1);
    }

    #[test]
    fn unknown_crate_is_reported() {
        let m = metadata(&[("dynode-new", &[])]);
        assert!(violations(&m).unwrap()[0].contains("has no rule"));
    }
}
