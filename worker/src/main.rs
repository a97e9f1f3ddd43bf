//! The `gprl-worker` binary: all of it lives in [`gprl_worker::cli`].

use std::process::ExitCode;

fn main() -> ExitCode {
    gprl_worker::cli::main()
}
