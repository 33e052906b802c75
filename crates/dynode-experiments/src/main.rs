//! The `dynode` binary: see `dynode --help` and the crate docs of `dynode_experiments`.

fn main() -> std::process::ExitCode {
    match dynode_experiments::cli::main_with_args(std::env::args_os()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
