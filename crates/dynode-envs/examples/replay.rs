//! Replays reference trajectory files (the format of `tests/fixtures/*.json`) on the matching
//! dynode-envs task and prints, per trajectory, the max abs deviation of state, observation and
//! reward; exits non-zero when any exceeds the acceptance tolerance.
//!
//!     cargo run --release -p dynode-envs --example replay -- tests/fixtures/dmc_reacher_easy.json

use std::process::ExitCode;

fn main() -> ExitCode {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: replay FILE...   (reference trajectory JSON files)");
        return ExitCode::from(2);
    }
    let mut ok = true;
    for path in &files {
        let report = std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|json| dynode_envs::reference::replay_json(&json).map_err(|e| e.to_string()));
        match report {
            Ok(r) => {
                println!("{path}\n{r}");
                ok &= r.passed();
            }
            Err(e) => {
                eprintln!("{path}: {e}");
                ok = false;
            }
        }
    }
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
