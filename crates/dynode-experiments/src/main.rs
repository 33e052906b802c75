//! The `dynode` binary: see `dynode --help` and the crate docs of `dynode_experiments`.
//!
//! Exit codes: 0 on success (also when stdout was closed early, `dynode tasks | head -1`: the
//! command still finished and wrote its files), 2 for usage errors (clap's, printed as clap
//! formats them), 1 for every other error (printed once as `error: ...` with its causes).
//! Rust ignores SIGPIPE, so a closed stdout is an EPIPE write error, handled by
//! `dynode_experiments::output`.

use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    match dynode_experiments::cli::main_with_args(std::env::args_os()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(usage) = e.downcast_ref::<clap::Error>() {
                // Already "error: ..." with clap's hints; a failed print has nowhere to go.
                let _ = usage.print();
                return ExitCode::from(u8::try_from(usage.exit_code()).unwrap_or(2));
            }
            let _ = writeln!(std::io::stderr().lock(), "error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
