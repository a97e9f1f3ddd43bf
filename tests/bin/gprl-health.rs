//! The `gprl-health` binary, built inside the tests crate so that `tests/tests/it/deploy.rs` finds it with
//! `env!("CARGO_BIN_EXE_e2e-gprl-health")`.

fn main() -> std::process::ExitCode {
    gprl_health::main()
}
