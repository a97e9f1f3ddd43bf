//! The `gprl` binary: everything lives in the library (`gprl_coordinator::cli`).

use std::process::ExitCode;

fn main() -> ExitCode {
    gprl_coordinator::cli::main()
}
