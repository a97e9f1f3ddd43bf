//! The `gprl-worker` binary, built inside the tests crate so that end-to-end tests find it with
//! `env!("CARGO_BIN_EXE_e2e-gprl-worker")`.

fn main() -> std::process::ExitCode {
    gprl_worker::cli::main()
}
