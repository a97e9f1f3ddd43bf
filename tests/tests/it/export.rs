//! `gprl export` through the real binary: tree policies (the recorded golden runs of every native
//! environment) and linear policies (trained here) export to Python, C and Rust, and `--check` finds every
//! action identical to the VM's with each installed toolchain; a tampered file fails the check, naming the
//! observation and both actions; a missing toolchain is skipped and said so; LaTeX comes out for both genomes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use gprl_tests::{bins, scratch, serial, write};

fn gprl(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(bins!().gprl);
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run gprl")
}

/// Runs gprl, which must succeed; its stdout.
fn ok(args: &[&str]) -> String {
    let out = gprl(args, &[]);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "gprl {args:?} failed:\n{stdout}\n{stderr}");
    stdout.into_owned()
}

/// Runs gprl, which must fail; its stdout and stderr together.
fn failed(args: &[&str], env: &[(&str, &str)]) -> String {
    let out = gprl(args, env);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success(), "gprl {args:?} should have failed:\n{text}");
    text
}

/// True when `tool --version` runs.
fn installed(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// `gprl export POLICY --check` passes, and says so for every installed toolchain (rustc always is: cargo
/// runs this test).
fn check_passes(policy: &str) -> String {
    let out = ok(&["export", policy, "--check"]);
    assert!(out.contains("observations (3000 from "), "{out}");
    for (lang, tool) in [("python", "python3"), ("c", "cc"), ("rust", "rustc")] {
        let line = out
            .lines()
            .find(|l| l.starts_with(&format!("{lang} (")))
            .unwrap_or_else(|| panic!("no {lang} line in:\n{out}"));
        if installed(tool) {
            assert!(line.contains(": all actions identical"), "{line}");
            assert!(line.contains("checked 4"), "a few thousand observations: {line}");
        } else {
            assert!(line.contains("skipped: "), "{line}");
        }
    }
    assert!(installed("rustc"), "rustc is on PATH when cargo runs the tests");
    out
}

fn golden(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("golden")
        .join(name)
        .join("policy.json")
        .display()
        .to_string()
}

#[test]
fn tree_policies_of_every_native_environment_pass_the_check() {
    let _serial = serial();
    for name in [
        "CartPole-v1-0",
        "Acrobot-v1-1",
        "MountainCar-v0-2",
        "MountainCarContinuous-v0-0",
        "Pendulum-v1-0",
    ] {
        check_passes(&golden(name));
    }
    // A run directory works as well as its policy.json.
    let dir = Path::new(&golden("Pendulum-v1-1"))
        .parent()
        .unwrap()
        .display()
        .to_string();
    check_passes(&dir);
}

/// A small linear GP run of `env` in `base`; the path of its policy.json.
fn train_linear(base: &Path, env: &str) -> PathBuf {
    let config = write(
        base,
        &format!("{env}.toml"),
        "seed = 3\n[evolution]\nmu = 16\nlambda = 16\ngenerations = 4\n[ucb]\nk = 8\n[schedule]\nlast = 4\n\
         [test]\nepisodes = 20\n",
    );
    let out = base.join(env);
    ok(&[
        "train",
        "--env",
        env,
        "--genome",
        "linear",
        "--config",
        &config.display().to_string(),
        "--out",
        &out.display().to_string(),
    ]);
    out.join("policy.json")
}

#[test]
fn linear_policies_pass_the_check_and_have_latex() {
    let _serial = serial();
    let base = scratch(env!("CARGO_TARGET_TMPDIR"), "export-linear");
    for env in ["CartPole-v1", "Pendulum-v1", "Acrobot-v1"] {
        let policy = train_linear(&base, env);
        let text = std::fs::read_to_string(&policy).unwrap();
        assert!(text.contains("\"genome\": \"linear\""), "{text}");
        let p = policy.display().to_string();
        check_passes(&p);
        let latex = ok(&["export", &p, "--latex"]);
        assert!(
            latex.starts_with("% gprl policy for ") && latex.contains("\\text{"),
            "{latex}"
        );
        assert!(
            latex.contains("\n% test: ") && latex.contains("\n% formula: "),
            "{latex}"
        );
    }
}

#[test]
fn a_tampered_file_fails_the_check_naming_the_observation_and_both_actions() {
    let _serial = serial();
    let base = scratch(env!("CARGO_TARGET_TMPDIR"), "export-tampered");
    // `(cos_theta - 17.73)·theta_dot / cos_theta`: the protected division's threshold moved by one
    // comparison, which only a divisor of exactly 1e-4 (one of the special observations) tells.
    let policy = golden("Pendulum-v1-1");
    let tampers = [
        ("python", "py", "if abs(b) > 1e-4", "if abs(b) >= 1e-4", "python3"),
        ("c", "c", "fabs(b) > 1e-4", "fabs(b) >= 1e-4", "cc"),
        ("rust", "rs", "b.abs() > 1e-4", "b.abs() >= 1e-4", "rustc"),
    ];
    for (lang, ext, from, to, tool) in tampers {
        if !installed(tool) {
            continue;
        }
        let file = base.join(format!("policy.{ext}"));
        let file_s = file.display().to_string();
        // -o with --check writes the file and checks it: it passes as written.
        let out = ok(&["export", &policy, "--check", "-o", &file_s]);
        assert!(out.contains(&format!("{lang} ({tool}): checked")), "{out}");
        let code = std::fs::read_to_string(&file).unwrap();
        assert_eq!(code.matches(from).count(), 1, "{code}");
        std::fs::write(&file, code.replace(from, to)).unwrap();
        let err = failed(&["export", &policy, "--check", "--code", &file_s], &[]);
        assert!(
            err.contains(&format!("{lang} ({tool}): checked ")) && err.contains(": MISMATCH at observation #"),
            "{err}"
        );
        assert!(
            err.contains("the VM gives [") && err.contains(", the exported code ["),
            "both actions: {err}"
        );
        assert!(err.contains("did not compute the VM's actions"), "{err}");
    }
    // Code that does not build is a failure too, not a pass.
    let broken = write(
        &base,
        "broken.rs",
        "pub fn policy(obs: &[f64; 3]) -> [f32; 1] { nonsense }\n",
    );
    let err = failed(
        &["export", &policy, "--check", "--code", &broken.display().to_string()],
        &[],
    );
    assert!(err.contains("rust (rustc): FAILED: compile failed"), "{err}");
}

#[test]
fn a_missing_toolchain_is_skipped_and_said_so() {
    let _serial = serial();
    let policy = golden("CartPole-v1-0");
    let missing = [("GPRL_CC", "/nonexistent/cc")];
    let out = gprl(&["export", &policy, "--check"], &missing);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("c (/nonexistent/cc): skipped: `/nonexistent/cc` not found"),
        "{stdout}"
    );
    assert!(stdout.contains("rust (rustc): checked"), "{stdout}");
    // Nothing checked at all is a failure, not a vacuous pass.
    let err = failed(&["export", &policy, "--check", "--lang", "c"], &missing);
    assert!(err.contains("skipped") && err.contains("nothing was checked"), "{err}");
}

#[test]
fn export_writes_files_refuses_bad_input_and_edited_policies() {
    let _serial = serial();
    let base = scratch(env!("CARGO_TARGET_TMPDIR"), "export-files");
    let policy = golden("Acrobot-v1-0");
    let file = base.join("acrobot.c");
    let printed = ok(&["export", &policy, "--lang", "c"]);
    ok(&["export", &policy, "--lang", "c", "-o", &file.display().to_string()]);
    assert_eq!(std::fs::read_to_string(&file).unwrap(), printed);
    let formula: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&policy).unwrap()).unwrap();
    let formula = formula["formula"].as_str().unwrap();
    assert!(
        printed.starts_with("/*\n * gprl policy for Acrobot-v1 (gprl-native "),
        "{printed}"
    );
    assert!(printed.contains(&format!(" *     {formula}\n")), "{printed}");
    assert!(
        printed.contains(" * test: ") && printed.contains("int policy(const double obs[6])"),
        "{printed}"
    );

    let latex = ok(&["export", &policy, "--lang", "latex"]);
    assert!(latex.contains("\\operatorname{argmax}"), "{latex}");

    let err = failed(&["export", &policy], &[]);
    assert!(err.contains("--lang is required"), "{err}");
    let err = failed(&["export", &policy, "--lang", "java"], &[]);
    assert!(err.contains("unknown language \"java\""), "{err}");
    let err = failed(&["export", &policy, "--check", "--lang", "latex"], &[]);
    assert!(err.contains("LaTeX is a formula"), "{err}");
    // An edited formula: the file does not match its genome, and nothing is exported.
    let text = std::fs::read_to_string(&policy)
        .unwrap()
        .replacen("\"formula\": \"", "\"formula\": \"x", 1);
    let edited = write(&base, "edited.json", &text);
    let err = failed(&["export", &edited.display().to_string(), "--lang", "python"], &[]);
    assert!(err.contains("the policy does not match itself: formula is"), "{err}");
}
