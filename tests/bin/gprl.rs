//! The `gprl` command, built inside the tests crate so end-to-end tests find it via `CARGO_BIN_EXE_e2e-gprl`.

fn main() -> std::process::ExitCode {
    gprl_coordinator::cli::main()
}
