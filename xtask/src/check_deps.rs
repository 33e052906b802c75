//! `cargo xtask check-deps`: enforce the dependency direction between the workspace crates.
//!
//! The table below is the single source of truth for the invariants listed in
//! docs/architecture.md. A new workspace crate must be added to it, or the check fails.

use std::path::Path;
use std::process::Command;

use anyhow::{Context, Result, bail};
use serde_json::Value;

/// Workspace crates each crate may depend on (any dependency kind), those of them it may depend on
/// only optionally (as a normal or build dependency: optional and not enabled by the `default`
/// feature; dev-dependencies are free), external crates it must not depend on, and those of the
/// forbidden ones it may still use optionally, behind a feature that is off by default.
struct Rule {
    krate: &'static str,
    allowed_workspace: &'static [&'static str],
    optional_only: &'static [&'static str],
    forbidden_external: &'static [&'static str],
    optional_external: &'static [&'static str],
}

/// Crates that only the experiments layer may use: IO, CLI, logging, plotting and file formats
/// (a rule's `optional_external` lets a library use one behind an optional feature).
const APP_ONLY: &[&str] = &[
    "rerun",
    "re_sdk",
    "re_sdk_types",
    "clap",
    "ron",
    "plotters",
    "indicatif",
    "anyhow",
    "safetensors",
    "npyz",
    "zip",
    "sha2",
    "csv",
    "png",
    "serde_path_to_error",
];

const RULES: &[Rule] = &[
    Rule {
        krate: "dynode-autodiff",
        allowed_workspace: &[],
        optional_only: &[],
        forbidden_external: APP_ONLY,
        // Feature `safetensors`: named arrays as safetensors files (exports, checkpoints).
        optional_external: &["safetensors"],
    },
    Rule {
        krate: "dynode-ode",
        // Feature `autodiff` (off by default): ODE states on autodiff tensors.
        allowed_workspace: &["dynode-autodiff"],
        optional_only: &["dynode-autodiff"],
        forbidden_external: APP_ONLY,
        optional_external: &[],
    },
    Rule {
        krate: "dynode-envs",
        allowed_workspace: &[],
        optional_only: &[],
        forbidden_external: APP_ONLY,
        optional_external: &[],
    },
    Rule {
        krate: "dynode-mujoco",
        allowed_workspace: &["dynode-envs"],
        optional_only: &[],
        forbidden_external: APP_ONLY,
        optional_external: &[],
    },
    Rule {
        krate: "dynode-dynamics",
        allowed_workspace: &["dynode-autodiff", "dynode-ode"],
        optional_only: &[],
        forbidden_external: APP_ONLY,
        // Feature `export`: exported models (safetensors + JSON, checked by SHA-256) that a
        // downstream crate loads without the CLI.
        optional_external: &["sha2"],
    },
    Rule {
        krate: "dynode-rl",
        allowed_workspace: &["dynode-autodiff", "dynode-dynamics", "dynode-envs"],
        optional_only: &[],
        forbidden_external: APP_ONLY,
        optional_external: &[],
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
        optional_only: &["dynode-mujoco"],
        forbidden_external: &[],
        optional_external: &[],
    },
    Rule {
        krate: "dynode-tests",
        allowed_workspace: &["*"],
        optional_only: &[],
        forbidden_external: &[],
        optional_external: &[],
    },
    Rule {
        krate: "xtask",
        allowed_workspace: &["*"],
        optional_only: &[],
        forbidden_external: &[],
        optional_external: &[],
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
                } else if rule.optional_only.contains(&dep_name) {
                    out.extend(not_optional(package, dep));
                }
            } else if rule.optional_external.contains(&dep_name) {
                out.extend(not_optional(package, dep));
            } else if rule.forbidden_external.contains(&dep_name) {
                out.push(format!(
                    "`{name}` must not depend on `{dep_name}` ({kind} dependency): IO, CLI and logging belong to dynode-experiments"
                ));
            }
        }
    }
    Ok(out)
}

/// What is wrong with `package`'s dependency `dep` that must be optional and off by default
/// (dev-dependencies are free).
fn not_optional(package: &Value, dep: &Value) -> Option<String> {
    let name = package["name"].as_str().unwrap_or_default();
    let dep_name = dep["name"].as_str().unwrap_or_default();
    let kind = dep["kind"].as_str().unwrap_or("normal");
    if kind == "dev" {
        None
    } else if dep["optional"].as_bool() != Some(true) {
        Some(format!(
            "`{name}` may depend on `{dep_name}` only optionally, behind a feature ({kind} dependency)"
        ))
    } else if enabled_by_default(package, dep_name) {
        Some(format!(
            "`{name}`'s default features enable its optional `{dep_name}`: keep it off by default"
        ))
    } else {
        None
    }
}

/// Whether `package`'s `default` feature enables its optional dependency `dep`, directly or
/// through other features (`dep:x`, `x/feature`, or the implicit feature `x`).
fn enabled_by_default(package: &Value, dep: &str) -> bool {
    let features = &package["features"];
    let mut todo = vec!["default".to_string()];
    let mut seen = Vec::new();
    while let Some(feature) = todo.pop() {
        if seen.contains(&feature) {
            continue;
        }
        for item in features[feature.as_str()].as_array().into_iter().flatten() {
            let item = item.as_str().unwrap_or_default();
            let target = item.strip_prefix("dep:").unwrap_or(item);
            if target == dep || item.strip_prefix(dep).is_some_and(|r| r.starts_with('/')) {
                return true;
            }
            todo.push(item.to_string());
        }
        seen.push(feature);
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Metadata of packages and their dependencies (normal ones; optional when the name ends in
    /// `?`).
    fn metadata(pkgs: &[(&str, &[&str])]) -> Value {
        let packages: Vec<Value> = pkgs
            .iter()
            .map(|(name, deps)| {
                let deps: Vec<Value> = deps
                    .iter()
                    .map(|d| {
                        let (d, optional) = d.strip_suffix('?').map_or((*d, false), |d| (d, true));
                        serde_json::json!({"name": d, "kind": null, "optional": optional})
                    })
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
            ("dynode-ode", &["dynode-autodiff?"]),
            ("dynode-envs", &["rand"]),
        ]);
        assert!(violations(&m).unwrap().is_empty());
    }

    #[test]
    fn a_required_optional_only_dependency_is_reported() {
        let m = metadata(&[
            ("dynode-ode", &["dynode-autodiff"]),
            ("dynode-autodiff", &[]),
        ]);
        let v = violations(&m).unwrap();
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].contains("only optionally"), "{v:?}");
    }

    #[test]
    fn an_optional_only_dependency_on_by_default_is_reported() {
        for default in [
            serde_json::json!({"default": ["autodiff"], "autodiff": ["dep:dynode-autodiff"]}),
            serde_json::json!({"default": ["dynode-autodiff/std"]}),
        ] {
            let mut m = metadata(&[
                ("dynode-ode", &["dynode-autodiff?"]),
                ("dynode-autodiff", &[]),
            ]);
            m["packages"][0]["features"] = default;
            let v = violations(&m).unwrap();
            assert_eq!(v.len(), 1, "{v:?}");
            assert!(v[0].contains("off by default"), "{v:?}");
        }
        let mut m = metadata(&[
            ("dynode-ode", &["dynode-autodiff?"]),
            ("dynode-autodiff", &[]),
        ]);
        m["packages"][0]["features"] =
            serde_json::json!({"default": [], "autodiff": ["dep:dynode-autodiff"]});
        assert!(violations(&m).unwrap().is_empty());
    }

    #[test]
    fn upward_dependency_is_reported() {
        let m = metadata(&[
            ("dynode-autodiff", &["dynode-ode"]),
            ("dynode-ode", &["dynode-autodiff?"]),
        ]);
        let v = violations(&m).unwrap();
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].contains("`dynode-autodiff` must not depend on `dynode-ode`"));
    }

    #[test]
    fn a_file_format_in_a_library_only_behind_an_optional_feature() {
        let ok = metadata(&[
            ("dynode-autodiff", &["safetensors?"]),
            ("dynode-dynamics", &["sha2?"]),
        ]);
        assert!(violations(&ok).unwrap().is_empty());
        let v = violations(&metadata(&[("dynode-autodiff", &["safetensors"])])).unwrap();
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(v[0].contains("only optionally"), "{v:?}");
        // Optional in one crate does not make it allowed in another.
        let v = violations(&metadata(&[("dynode-rl", &["safetensors?"])])).unwrap();
        assert_eq!(v.len(), 1, "{v:?}");
    }

    #[test]
    fn logging_in_a_library_is_reported() {
        for sdk in ["rerun", "re_sdk", "re_sdk_types"] {
            let m = metadata(&[("dynode-rl", &[sdk])]);
            assert_eq!(violations(&m).unwrap().len(), 1, "{sdk}");
        }
    }

    #[test]
    fn unknown_crate_is_reported() {
        let m = metadata(&[("dynode-new", &[])]);
        assert!(violations(&m).unwrap()[0].contains("has no rule"));
    }
}
