//! The `gprl-health` binary: all of it lives in [`gprl_health::main`].

use std::process::ExitCode;

fn main() -> ExitCode {
    gprl_health::main()
}
