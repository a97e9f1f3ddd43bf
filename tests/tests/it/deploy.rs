//! Checks of `deploy/`: the recipes must stay true to the binaries they start.
//!
//! Static: every YAML file parses (and every Kubernetes document names its kind); every flag given to a gprl
//! command anywhere in `deploy/` (compose and Kubernetes argument lists, Dockerfile entrypoints and health checks,
//! Slurm and shell scripts, the systemd unit, the README and comments) exists in that command's `--help`; every
//! shell script passes `bash -n`, and shellcheck where it is installed; the images are pinned by tag and digest,
//! run as a non-root user and have a health check; the Kubernetes workers' slots are their CPU request; with
//! kubectl installed, every overlay renders and its rendered commands pass the same flag check.
//!
//! Functional: both health probes against a real coordinator; `gprl-train-or-resume` starting, resuming and
//! finishing a run; and the Slurm script's time-limit path (USR1 → checkpoint → requeue → resume) with `srun` and
//! `scontrol` replaced by stand-ins that run the steps on this machine, ending with the same front as an
//! uninterrupted run.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use gprl_tests::{Proc, arg, assert_same_front, bins, embedded_run, repo, scratch, serial, start_remote_run, write};
use yaml_rust2::{Yaml, YamlLoader};

// ---------------------------------------------------------------------------------------------------------------
// The files.

fn deploy_dir() -> PathBuf {
    repo().join("deploy")
}

/// Every file under `dir`, sorted.
fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap_or_else(|e| panic!("{}: {e}", d.display())) {
            let path = entry.expect("directory entry").path();
            if path.is_dir() {
                stack.push(path);
            } else {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

fn rel(path: &Path) -> String {
    path.strip_prefix(repo()).unwrap_or(path).display().to_string()
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn is_yaml(path: &Path) -> bool {
    matches!(path.extension().and_then(|e| e.to_str()), Some("yaml" | "yml"))
}

fn is_dockerfile(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.ends_with("Dockerfile"))
}

/// A shell script: a `#!` line naming bash or sh.
fn is_shell_script(path: &Path) -> bool {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let first = text.lines().next().unwrap_or("");
    first.starts_with("#!") && (first.contains("bash") || first.ends_with("/sh"))
}

fn yaml_docs(path: &Path) -> Vec<Yaml> {
    YamlLoader::load_from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", rel(path)))
}

/// A scalar as the string a container runtime would pass (`3600` and `"3600"` alike).
fn scalar(y: &Yaml) -> Option<String> {
    match y {
        Yaml::String(s) | Yaml::Real(s) => Some(s.clone()),
        Yaml::Integer(i) => Some(i.to_string()),
        Yaml::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}

fn strings(y: &Yaml) -> Vec<String> {
    match y {
        Yaml::Array(items) => items.iter().filter_map(scalar).collect(),
        other => scalar(other).into_iter().collect(),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Which command a flag is given to.

/// Names that start a gprl command, and the command whose `--help` lists their flags.
fn command_of(word: &str) -> Option<&'static str> {
    // A path (`/usr/local/bin/gprl-worker`, `ExecStart=/usr/local/bin/gprl-worker`) names its last part.
    let base = word.rsplit(['/', '=']).next().unwrap_or(word);
    Some(match base {
        "gprl" => "gprl",
        // It runs `gprl train`, passing the flags on (deploy/bin/gprl-train-or-resume).
        "gprl-train-or-resume" => "gprl train",
        "gprl-worker" => "gprl-worker",
        "gprl-py-worker" | "gprl_py_worker" => "gprl-py-worker",
        "gprl-health" => "gprl-health",
        "gprl_py_worker.health" => "gprl_py_worker.health",
        _ => return None,
    })
}

fn subcommands(command: &str) -> &'static [&'static str] {
    match command {
        "gprl" => &["train", "eval", "show", "bench"],
        "gprl-worker" => &["conformance", "run", "envs", "disasm"],
        _ => &[],
    }
}

/// One flag given to one command, and where.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct FlagUse {
    command: String,
    flag: String,
    place: String,
}

/// One word of a command line as written in a file: without quotes, backticks and brackets, `${VAR:-default}` as
/// its default, and whether it ends a clause of prose (`gprl: …`, `… --signal,`).
fn clean(raw: &str) -> (String, bool) {
    let quote = |c: char| matches!(c, '"' | '\'' | '`' | '[' | ']' | '(' | ')' | '{' | '}');
    let punct = |c: char| matches!(c, ',' | '.' | ';' | ':');
    // Quotes and punctuation in either order: `--help`, and "--help",.
    let ends = raw.trim_end_matches(quote).ends_with(punct) || raw.trim_end_matches(punct).ends_with(')');
    let mut word = raw
        .trim_start_matches(quote)
        .trim_end_matches(|c| quote(c) || punct(c))
        .to_string();
    if let Some(inner) = word.strip_prefix("${").or_else(|| word.strip_prefix('$'))
        && let Some((_, default)) = inner.split_once(":-")
    {
        word = default.trim_end_matches('}').to_string();
    }
    (word, ends)
}

/// The flags each gprl command on `line` is given: a command starts at a gprl binary's name (and its subcommand,
/// if one follows) and runs to the end of the line, a shell operator, or the end of a clause.
fn flag_uses(line: &str, place: &str) -> Vec<FlagUse> {
    let mut out = Vec::new();
    let mut current: Option<String> = None;
    let mut expect_sub = false;
    for raw in line.split_whitespace() {
        if matches!(raw, "&&" | "||" | ";" | "|" | "&" | ">" | ">>" | "2>" | "#") {
            current = None;
            continue;
        }
        let (word, ends) = clean(raw);
        if let Some(command) = command_of(&word) {
            // `gprl:` (a log prefix in prose) names no command.
            current = (!ends).then(|| command.to_string());
            expect_sub = !subcommands(command).is_empty();
            continue;
        }
        let Some(command) = current.clone() else { continue };
        if expect_sub {
            expect_sub = false;
            if subcommands(&command).contains(&word.as_str()) {
                current = Some(format!("{command} {word}"));
                continue;
            }
        }
        if let Some(name) = word.strip_prefix("--")
            && name.starts_with(|c: char| c.is_ascii_alphanumeric())
        {
            let flag = word.split('=').next().unwrap_or(&word).to_string();
            out.push(FlagUse {
                command: command.clone(),
                flag,
                place: place.to_string(),
            });
        }
        if ends {
            current = None;
        }
    }
    out
}

/// The logical lines of a shell-like text: backslash continuations joined.
fn logical_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut pending = String::new();
    for line in text.lines() {
        if let Some(head) = line.strip_suffix('\\') {
            pending.push_str(head);
            pending.push(' ');
        } else {
            pending.push_str(line);
            out.push(std::mem::take(&mut pending));
        }
    }
    if !pending.is_empty() {
        out.push(pending);
    }
    out
}

/// One stage of a Dockerfile.
#[derive(Debug, Default, Clone)]
struct Stage {
    name: Option<String>,
    base: String,
    entrypoint: Option<Vec<String>>,
    cmd: Option<Vec<String>>,
    user: Option<String>,
    healthcheck: Option<Vec<String>>,
}

/// A JSON array instruction (`["gprl-worker", "--help"]`).
fn json_words(text: &str, place: &str) -> Vec<String> {
    serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{place}: not a JSON array ({e}): {text}"))
}

/// The stages of a Dockerfile and its `ARG NAME=default` values.
fn dockerfile(path: &Path) -> (Vec<Stage>, BTreeMap<String, String>) {
    let mut stages: Vec<Stage> = Vec::new();
    let mut args = BTreeMap::new();
    for line in logical_lines(&read(path)) {
        let line = line.trim();
        let (instr, rest) = line.split_once(char::is_whitespace).unwrap_or((line, ""));
        let rest = rest.trim();
        match instr.to_ascii_uppercase().as_str() {
            "ARG" if stages.is_empty() => {
                if let Some((k, v)) = rest.split_once('=') {
                    args.insert(k.to_string(), v.to_string());
                }
            }
            "FROM" => {
                let words: Vec<&str> = rest.split_whitespace().collect();
                let name = match words.as_slice() {
                    [_, as_, name] if as_.eq_ignore_ascii_case("as") => Some(name.to_string()),
                    _ => None,
                };
                stages.push(Stage {
                    name,
                    base: words[0].to_string(),
                    ..Stage::default()
                });
            }
            "ENTRYPOINT" => stages.last_mut().expect("a stage").entrypoint = Some(json_words(rest, &rel(path))),
            "CMD" => stages.last_mut().expect("a stage").cmd = Some(json_words(rest, &rel(path))),
            "USER" => stages.last_mut().expect("a stage").user = Some(rest.to_string()),
            "HEALTHCHECK" => {
                let (_, cmd) = rest
                    .split_once("CMD")
                    .unwrap_or_else(|| panic!("{}: HEALTHCHECK without CMD", rel(path)));
                stages.last_mut().expect("a stage").healthcheck = Some(json_words(cmd, &rel(path)));
            }
            _ => {}
        }
    }
    (stages, args)
}

/// A stage's value of `field`, inherited from the stage it is built `FROM` when it sets none.
fn inherited<T: Clone>(stages: &[Stage], target: Option<&str>, field: fn(&Stage) -> Option<T>) -> Option<T> {
    let mut stage = match target {
        Some(t) => stages.iter().find(|s| s.name.as_deref() == Some(t))?,
        None => stages.last()?,
    };
    loop {
        if let Some(v) = field(stage) {
            return Some(v);
        }
        stage = stages.iter().find(|s| s.name.as_deref() == Some(stage.base.as_str()))?;
    }
}

/// The command line an image runs: its ENTRYPOINT followed by `args`.
fn image_entrypoint(dockerfile_path: &Path, target: Option<&str>) -> Vec<String> {
    let (stages, _) = dockerfile(dockerfile_path);
    inherited(&stages, target, |s| s.entrypoint.clone())
        .unwrap_or_else(|| panic!("{}: no ENTRYPOINT for target {target:?}", rel(dockerfile_path)))
}

/// Every command line in a YAML document: containers' and compose services' `command`/`args` (with the image's
/// entrypoint when a compose service gives none), and every string (shell snippets, patches) line by line.
fn yaml_lines(y: &Yaml, compose_dir: Option<&Path>, out: &mut Vec<String>) {
    match y {
        Yaml::Hash(h) => {
            let key = |k: &str| h.get(&Yaml::String(k.to_string()));
            let is_container = key("image").is_some() && (key("command").is_some() || key("args").is_some());
            if is_container {
                let mut argv = Vec::new();
                if let Some(ep) = key("entrypoint") {
                    argv.extend(strings(ep));
                } else if let (Some(dir), Some(build)) = (compose_dir, key("build")) {
                    // A compose service without `entrypoint:` runs its image's ENTRYPOINT with `command:`.
                    let file = dir.join(build["context"].as_str().unwrap_or(".")).join(
                        build["dockerfile"]
                            .as_str()
                            .expect("compose build names its dockerfile"),
                    );
                    argv.extend(image_entrypoint(&file, build["target"].as_str()));
                }
                if let Some(c) = key("command") {
                    argv.extend(strings(c));
                }
                if let Some(a) = key("args") {
                    argv.extend(strings(a));
                }
                out.push(argv.join(" "));
            }
            for v in h.values() {
                yaml_lines(v, compose_dir, out);
            }
        }
        Yaml::Array(items) => items.iter().for_each(|v| yaml_lines(v, compose_dir, out)),
        Yaml::String(s) => out.extend(logical_lines(s)),
        _ => {}
    }
}

/// Every command line of a file under deploy/.
fn command_lines(path: &Path) -> Vec<String> {
    let text = read(path);
    let mut lines: Vec<String> = Vec::new();
    if is_yaml(path) {
        // Comments too: the commands they show must work as written.
        lines.extend(
            text.lines()
                .filter(|l| l.trim_start().starts_with('#'))
                .map(str::to_string),
        );
        let compose_dir = path
            .file_name()
            .is_some_and(|n| n == "compose.yaml")
            .then(|| path.parent().unwrap());
        for doc in yaml_docs(path) {
            yaml_lines(&doc, compose_dir, &mut lines);
        }
    } else if is_dockerfile(path) {
        let (stages, _) = dockerfile(path);
        for stage in &stages {
            if stage.entrypoint.is_some() || stage.cmd.is_some() {
                let name = stage.name.as_deref();
                let mut argv = inherited(&stages, name, |s| s.entrypoint.clone()).unwrap_or_default();
                argv.extend(stage.cmd.clone().unwrap_or_default());
                lines.push(argv.join(" "));
            }
            if let Some(check) = &stage.healthcheck {
                lines.push(check.join(" "));
            }
        }
        // RUN lines and comments.
        lines.extend(logical_lines(&text).into_iter().filter(|l| !l.contains('[')));
    } else {
        lines.extend(logical_lines(&text));
    }
    lines
}

/// The flags a gprl command's `--help` lists.
fn help_flags(command: &str) -> BTreeSet<String> {
    let b = bins!();
    let venv_python = repo().join(".venv/bin/python");
    let mut words: Vec<&str> = command.split(' ').collect();
    let mut cmd = match words.remove(0) {
        "gprl" => Command::new(b.gprl),
        "gprl-worker" => Command::new(b.worker),
        "gprl-health" => Command::new(env!("CARGO_BIN_EXE_e2e-gprl-health")),
        module @ ("gprl-py-worker" | "gprl_py_worker.health") => {
            // The source tree's worker, not whatever copy is installed.
            let mut c = Command::new(&venv_python);
            let module = if module == "gprl-py-worker" {
                "gprl_py_worker"
            } else {
                module
            };
            c.args(["-m", module]).env("PYTHONPATH", repo().join("py-worker"));
            c
        }
        other => panic!("no help for {other}"),
    };
    let out = cmd
        .args(&words)
        .arg("--help")
        .output()
        .unwrap_or_else(|e| panic!("{command} --help: {e}"));
    assert!(
        out.status.success(),
        "{command} --help failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let flags: BTreeSet<String> = text
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '-'))
        .filter(|w| w.starts_with("--") && w.len() > 2)
        .map(str::to_string)
        .collect();
    assert!(flags.contains("--help"), "{command} --help lists no flags:\n{text}");
    flags
}

/// The uses of flags whose command does not list them.
fn unknown_flags(uses: &[FlagUse]) -> Vec<String> {
    let mut help: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut bad = Vec::new();
    for u in uses {
        let flags = help.entry(u.command.clone()).or_insert_with(|| help_flags(&u.command));
        if !flags.contains(&u.flag) {
            bad.push(format!(
                "{}: `{} {}` is not in `{} --help`",
                u.place, u.command, u.flag, u.command
            ));
        }
    }
    bad
}

fn all_flag_uses() -> Vec<FlagUse> {
    let mut uses = Vec::new();
    for path in files_under(&deploy_dir()) {
        for line in command_lines(&path) {
            uses.extend(flag_uses(&line, &rel(&path)));
        }
    }
    uses
}

// ---------------------------------------------------------------------------------------------------------------
// Static checks.

#[test]
fn every_yaml_file_under_deploy_parses() {
    let mut parsed = 0;
    for path in files_under(&deploy_dir()).into_iter().filter(|p| is_yaml(p)) {
        let docs = yaml_docs(&path);
        assert!(!docs.is_empty(), "{}: no YAML document", rel(&path));
        if rel(&path).contains("kubernetes/") {
            for doc in &docs {
                assert!(
                    doc["apiVersion"].as_str().is_some() && doc["kind"].as_str().is_some(),
                    "{}: a Kubernetes document without apiVersion and kind: {doc:?}",
                    rel(&path)
                );
            }
        }
        parsed += 1;
    }
    // compose.yaml, four base files and two overlays at least: a walk that finds none must not pass.
    assert!(parsed >= 7, "only {parsed} YAML files found under deploy/");
}

#[test]
fn a_bad_yaml_file_is_refused() {
    assert!(YamlLoader::load_from_str("args: [--env, CartPole-v1\nimage: x\n").is_err());
}

#[test]
fn every_flag_given_to_a_gprl_command_in_deploy_exists() {
    let _serial = serial();
    let uses = all_flag_uses();
    // The extractor must see every kind of file: a compose argument list, a Kubernetes one, a Dockerfile health
    // check, a Slurm script, the systemd unit.
    let seen: BTreeSet<(String, String, String)> = uses
        .iter()
        .map(|u| (u.place.clone(), u.command.clone(), u.flag.clone()))
        .collect();
    for (place, command, flag) in [
        ("deploy/compose.yaml", "gprl train", "--listen"),
        ("deploy/compose.yaml", "gprl-py-worker", "--procs"),
        ("deploy/kubernetes/base/coordinator.yaml", "gprl train", "--token-file"),
        ("deploy/kubernetes/base/rust-worker.yaml", "gprl-worker", "--slots"),
        ("deploy/docker/rust.Dockerfile", "gprl-health", "--of-worker"),
        (
            "deploy/docker/python.Dockerfile",
            "gprl_py_worker.health",
            "--of-worker",
        ),
        ("deploy/docker/python.Dockerfile", "gprl-py-worker", "--check"),
        ("deploy/slurm/gprl-train.sbatch", "gprl train", "--listen"),
        ("deploy/slurm/gprl-train-hetjob.sbatch", "gprl-py-worker", "--procs"),
        (
            "deploy/systemd/gprl-worker.service",
            "gprl-worker",
            "--reconnect-timeout",
        ),
    ] {
        let key = (place.to_string(), command.to_string(), flag.to_string());
        assert!(
            seen.contains(&key),
            "the flag check did not see `{command} {flag}` in {place}"
        );
    }
    let bad = unknown_flags(&uses);
    assert!(bad.is_empty(), "flags that do not exist:\n{}", bad.join("\n"));
    println!("{} flag uses in deploy/ checked", uses.len());
}

#[test]
fn the_flag_check_catches_an_unknown_flag() {
    let _serial = serial();
    let line = r#"srun -w "$HOST" gprl train --env X --no-such-flag=1 --listen "0.0.0.0:1" & gprl-worker --slotz 4"#;
    let uses = flag_uses(line, "test");
    let got: Vec<(&str, &str)> = uses.iter().map(|u| (u.command.as_str(), u.flag.as_str())).collect();
    assert_eq!(
        got,
        [
            ("gprl train", "--env"),
            ("gprl train", "--no-such-flag"),
            ("gprl train", "--listen"),
            ("gprl-worker", "--slotz")
        ]
    );
    let bad = unknown_flags(&uses);
    assert_eq!(bad.len(), 2, "{bad:?}");
    // Prose: a log prefix is no command, and a clause ends a command.
    assert!(flag_uses("echo gprl: see --resume", "test").is_empty());
    assert_eq!(flag_uses("(gprl train --resume DIR, --signal)", "test").len(), 1);
}

#[test]
fn every_shell_script_passes_bash_n_and_shellcheck() {
    let scripts: Vec<PathBuf> = files_under(&deploy_dir())
        .into_iter()
        .filter(|p| is_shell_script(p))
        .collect();
    assert!(scripts.len() >= 4, "only {} scripts found: {scripts:?}", scripts.len());
    for script in &scripts {
        let out = Command::new("bash")
            .arg("-n")
            .arg(script)
            .output()
            .expect("run bash -n");
        assert!(
            out.status.success(),
            "bash -n {}:\n{}",
            rel(script),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    match Command::new("shellcheck").arg("--version").output() {
        Ok(v) if v.status.success() => {
            let out = Command::new("shellcheck")
                .args(&scripts)
                .output()
                .expect("run shellcheck");
            assert!(
                out.status.success(),
                "shellcheck:\n{}",
                String::from_utf8_lossy(&out.stdout)
            );
        }
        _ => println!("shellcheck skipped: not installed (apt-get install shellcheck); bash -n passed"),
    }
}

#[test]
fn the_slurm_scripts_share_one_copy_of_their_functions() {
    let slurm = deploy_dir().join("slurm");
    let block = |name: &str| {
        let text = read(&slurm.join(name));
        let start = text
            .find("# --- shared by the gprl sbatch scripts")
            .unwrap_or_else(|| panic!("{name}: no shared block"));
        let end = text
            .find("# --- end of the shared functions ---")
            .expect("end of the shared block");
        text[start..end].to_string()
    };
    assert!(
        block("gprl-train.sbatch") == block("gprl-train-hetjob.sbatch"),
        "the shared functions of gprl-train.sbatch and gprl-train-hetjob.sbatch differ: copy the one block to both"
    );
    let function = |text: &str| {
        let start = text.find("gprl_finished() {").expect("gprl_finished");
        text[start..start + text[start..].find("\n}\n").expect("end of gprl_finished")].to_string()
    };
    assert_eq!(
        function(&read(&slurm.join("gprl-workers.sbatch"))),
        function(&block("gprl-train.sbatch"))
    );
    for name in ["gprl-train.sbatch", "gprl-train-hetjob.sbatch"] {
        let text = read(&slurm.join(name));
        for directive in ["#SBATCH --signal=B:USR1@", "#SBATCH --requeue"] {
            assert!(text.contains(directive), "{name}: no `{directive}`");
        }
    }
}

/// `name:tag@sha256:<64 hex digits>`.
fn pinned(image: &str) -> bool {
    let Some((name_tag, digest)) = image.split_once("@sha256:") else {
        return false;
    };
    name_tag.contains(':') && digest.len() == 64 && digest.chars().all(|c| c.is_ascii_hexdigit())
}

#[test]
fn the_images_are_pinned_run_as_a_user_and_check_their_health() {
    let docker = deploy_dir().join("docker");
    let mut finals = 0;
    for path in files_under(&docker).into_iter().filter(|p| is_dockerfile(p)) {
        let (stages, args) = dockerfile(&path);
        for stage in &stages {
            let base = stage.base.trim_start_matches("${").trim_end_matches('}');
            let image = args.get(base).map(String::as_str).unwrap_or(base);
            let is_stage = stages.iter().any(|s| s.name.as_deref() == Some(image));
            assert!(
                is_stage || pinned(image),
                "{}: base image {image} is not pinned by tag and digest",
                rel(&path)
            );
        }
        // The final stages: those no other stage builds on, and the named targets compose builds.
        for stage in stages.iter().filter(|s| {
            !stages.iter().any(|o| Some(o.base.as_str()) == s.name.as_deref()) && s.name.as_deref() != Some("build")
        }) {
            let name = stage.name.as_deref();
            let user = inherited(&stages, name, |s| s.user.clone());
            let user = user.unwrap_or_else(|| panic!("{}: stage {name:?} runs as root", rel(&path)));
            assert!(
                !user.starts_with("0") && !user.starts_with("root"),
                "{}: USER {user}",
                rel(&path)
            );
            let check = inherited(&stages, name, |s| s.healthcheck.clone());
            let check = check.unwrap_or_else(|| panic!("{}: stage {name:?} has no HEALTHCHECK", rel(&path)));
            assert!(
                check.iter().any(|w| w == "gprl-health" || w == "gprl_py_worker.health"),
                "{}: the health check of {name:?} does not use the gRPC health probe: {check:?}",
                rel(&path)
            );
            finals += 1;
        }
    }
    assert_eq!(finals, 3, "coordinator, Rust worker and Python worker images");

    let compose = &yaml_docs(&deploy_dir().join("compose.yaml"))[0];
    let services = compose["services"].as_hash().expect("compose services");
    for (name, replicas) in [("coordinator", 1), ("rust-worker", 2), ("python-worker", 1)] {
        let service = &compose["services"][name];
        assert!(!service.is_badvalue(), "compose.yaml has no service {name}");
        let count = service["deploy"]["replicas"].as_i64().unwrap_or(1);
        assert_eq!(count, replicas, "compose.yaml: replicas of {name}");
    }
    for (_, service) in services {
        if let Some(file) = service["build"]["dockerfile"].as_str() {
            let path = deploy_dir()
                .join(service["build"]["context"].as_str().unwrap_or("."))
                .join(file);
            assert!(
                path.is_file(),
                "compose.yaml builds {} which does not exist",
                path.display()
            );
            if let Some(target) = service["build"]["target"].as_str() {
                let (stages, _) = dockerfile(&path);
                assert!(
                    stages.iter().any(|s| s.name.as_deref() == Some(target)),
                    "no stage {target} in {file}"
                );
            }
        }
    }
}

/// Every container of the Kubernetes documents `docs`, with the documents' kind and name.
fn containers(docs: &[Yaml]) -> Vec<(String, String, Yaml)> {
    let mut out = Vec::new();
    for doc in docs {
        for c in doc["spec"]["template"]["spec"]["containers"]
            .as_vec()
            .into_iter()
            .flatten()
        {
            let (kind, name) = (
                doc["kind"].as_str().unwrap_or(""),
                doc["metadata"]["name"].as_str().unwrap_or(""),
            );
            out.push((kind.to_string(), name.to_string(), c.clone()));
        }
    }
    out
}

/// Checks the workloads of rendered or base Kubernetes documents: every container names its command (so the flag
/// check knows whose flags its args are); a worker's `--slots`/`--procs` is its CPU request; the coordinator has
/// grpc readiness and liveness probes on the health service, keeps its run directory on a claim and resumes.
fn check_workloads(docs: &[Yaml], place: &str) -> usize {
    let mut checked = 0;
    for (kind, name, c) in containers(docs) {
        let command = strings(&c["command"]);
        let args = strings(&c["args"]);
        assert!(!command.is_empty(), "{place}: {kind} {name} does not name its command");
        for flag in ["--slots", "--procs"] {
            let Some(i) = args.iter().position(|a| a == flag) else {
                continue;
            };
            let value = &args[i + 1];
            let var = value
                .strip_prefix("$(")
                .and_then(|v| v.strip_suffix(')'))
                .unwrap_or_else(|| panic!("{place}: {name} {flag} {value} is not the CPU request"));
            let env = c["env"]
                .as_vec()
                .into_iter()
                .flatten()
                .find(|e| e["name"].as_str() == Some(var));
            let env = env.unwrap_or_else(|| panic!("{place}: {name} has no env {var}"));
            let field = &env["valueFrom"]["resourceFieldRef"];
            assert_eq!(
                field["resource"].as_str(),
                Some("requests.cpu"),
                "{place}: {name} {var}"
            );
            assert_eq!(scalar(&field["divisor"]).as_deref(), Some("1"), "{place}: {name} {var}");
            let cpu = scalar(&c["resources"]["requests"]["cpu"]).unwrap_or_default();
            assert!(
                cpu.parse::<u32>().is_ok_and(|n| n >= 1),
                "{place}: {name} requests {cpu:?} CPUs, not whole cores"
            );
            assert_eq!(
                scalar(&c["resources"]["limits"]["cpu"]),
                Some(cpu),
                "{place}: {name}: limit = request"
            );
            checked += 1;
        }
        if command.iter().any(|w| w == "gprl-train-or-resume") {
            for probe in ["readinessProbe", "livenessProbe"] {
                let grpc = &c[probe]["grpc"];
                assert_eq!(
                    grpc["service"].as_str(),
                    Some(gprl_health::DEFAULT_SERVICE),
                    "{place}: {probe}"
                );
                let port = grpc["port"].as_i64().expect("probe port").to_string();
                let listen = args.iter().position(|a| a == "--listen").map(|i| args[i + 1].clone());
                assert!(
                    listen.is_some_and(|l| l.ends_with(&format!(":{port}"))),
                    "{place}: {probe} port {port}"
                );
            }
            let run_dir = c["env"]
                .as_vec()
                .into_iter()
                .flatten()
                .find(|e| e["name"].as_str() == Some("GPRL_RUN_DIR"));
            let run_dir = run_dir.and_then(|e| e["value"].as_str()).expect("GPRL_RUN_DIR");
            let mounts = c["volumeMounts"].as_vec().expect("volume mounts");
            let mount = mounts
                .iter()
                .find(|m| m["mountPath"].as_str().is_some_and(|p| run_dir.starts_with(p)))
                .unwrap_or_else(|| panic!("{place}: nothing mounted at {run_dir}"));
            let claimed = docs.iter().any(|d| {
                d["spec"]["template"]["spec"]["volumes"]
                    .as_vec()
                    .into_iter()
                    .flatten()
                    .any(|v| v["name"] == mount["name"] && !v["persistentVolumeClaim"]["claimName"].is_badvalue())
            });
            assert!(
                claimed,
                "{place}: the run directory {run_dir} is not on a PersistentVolumeClaim"
            );
            checked += 1;
        }
    }
    checked
}

#[test]
fn the_kubernetes_base_sizes_slots_by_cpu_and_probes_health() {
    let base = deploy_dir().join("kubernetes/base");
    let docs: Vec<Yaml> = files_under(&base)
        .into_iter()
        .filter(|p| is_yaml(p) && !p.ends_with("kustomization.yaml"))
        .flat_map(|p| yaml_docs(&p))
        .collect();
    // Two worker Deployments and the coordinator.
    assert_eq!(check_workloads(&docs, "deploy/kubernetes/base"), 3);
}

#[test]
fn every_kustomize_overlay_renders_and_passes_the_checks() {
    let _serial = serial();
    if !Command::new("kubectl")
        .args(["version", "--client"])
        .output()
        .is_ok_and(|o| o.status.success())
    {
        println!("kubectl kustomize skipped: kubectl is not installed; the base and overlay files were parsed");
        return;
    }
    let overlays = deploy_dir().join("kubernetes/overlays");
    let mut rendered = 0;
    for entry in std::fs::read_dir(&overlays).expect("overlays") {
        let dir = entry.expect("overlay").path();
        let out = Command::new("kubectl")
            .arg("kustomize")
            .arg(&dir)
            .output()
            .expect("run kubectl kustomize");
        let place = format!("kubectl kustomize {}", rel(&dir));
        assert!(
            out.status.success(),
            "{place}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let docs = YamlLoader::load_from_str(&String::from_utf8_lossy(&out.stdout)).expect("rendered YAML");
        let kinds: BTreeSet<&str> = docs.iter().filter_map(|d| d["kind"].as_str()).collect();
        for kind in ["Job", "Deployment", "Service", "PersistentVolumeClaim"] {
            assert!(kinds.contains(kind), "{place}: no {kind}");
        }
        assert_eq!(check_workloads(&docs, &place), 3, "{place}");
        let mut uses = Vec::new();
        for doc in &docs {
            let mut lines = Vec::new();
            yaml_lines(doc, None, &mut lines);
            uses.extend(lines.iter().flat_map(|l| flag_uses(l, &place)));
        }
        assert!(
            uses.iter().any(|u| u.command == "gprl train"),
            "{place}: no coordinator flags seen"
        );
        let bad = unknown_flags(&uses);
        assert!(bad.is_empty(), "{}", bad.join("\n"));
        rendered += 1;
    }
    assert!(rendered >= 2, "only {rendered} overlays");
}

// ---------------------------------------------------------------------------------------------------------------
// Functional checks.

/// A run of a few hundred cheap generations: long enough to be stopped in the middle, a few seconds in all.
const LONG_CARTPOLE: &str = "seed = 11\n\
[env]\nid = \"CartPole-v1\"\n\
[evolution]\nmu = 8\nlambda = 8\ngenerations = 300\n\
[ucb]\nk = 4\n\
[schedule]\nlast = 2\n\
[test]\nepisodes = 20\n";

#[test]
fn both_health_probes_answer_for_a_real_coordinator() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "deploy-health");
    let cfg = write(&dir, "run.toml", LONG_CARTPOLE);
    let out = dir.join("run");
    // With no worker, the coordinator waits: its health service answers meanwhile.
    let (mut coordinator, port) = start_remote_run(bins!(), &cfg, &out, &["--worker-wait", "60"]);
    let url = format!("http://127.0.0.1:{port}");
    let rust = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_e2e-gprl-health"))
            .args(args)
            .output()
            .expect("run gprl-health")
    };
    let serving = rust(&[&url]);
    assert!(serving.status.success(), "{}", String::from_utf8_lossy(&serving.stderr));
    assert_eq!(rust(&[&url, "--service", "no.such.Service"]).status.code(), Some(1));

    let python = Command::new(repo().join(".venv/bin/python"))
        .args(["-m", "gprl_py_worker.health", &url])
        .env("PYTHONPATH", repo().join("py-worker"))
        .output()
        .expect("run the Python health probe");
    assert!(python.status.success(), "{}", String::from_utf8_lossy(&python.stderr));
    assert!(String::from_utf8_lossy(&python.stdout).contains("is serving gprl.v1.Coordinator"));
    coordinator.kill();
}

/// `deploy/bin/gprl-train-or-resume` with `GPRL_BIN` = this crate's `gprl`.
fn train_or_resume(run_dir: &Path, args: &[&str]) -> Proc {
    let mut cmd = Command::new("bash");
    cmd.arg(deploy_dir().join("bin/gprl-train-or-resume"))
        .args(args)
        .env("GPRL_BIN", bins!().gprl)
        .env("GPRL_RUN_DIR", run_dir);
    Proc::spawn("gprl-train-or-resume", cmd)
}

#[test]
fn train_or_resume_starts_resumes_and_finishes_a_run() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "deploy-train-or-resume");
    let cfg = write(&dir, "run.toml", LONG_CARTPOLE);
    let run = dir.join("run");
    let limit = Duration::from_secs(120);
    // The same command line every time, as a restarted pod or container gets it.
    let common = ["--config", arg(&cfg), "--threads", "2"];

    let mut first = train_or_resume(&run, &[&common[..], &["--stop-after-generations", "5"]].concat());
    first.assert_success(limit);
    assert!(first.output().contains("starting a new run"), "{}", first.dump());
    assert!(run.join("checkpoint.json").is_file() && !run.join("policy.json").exists());

    let mut second = train_or_resume(&run, &common);
    second.assert_success(limit);
    let log = second.output();
    assert!(log.contains("resuming the run"), "{log}");
    assert!(
        !log.contains("from generation 0"),
        "the run started over instead of resuming:\n{log}"
    );
    assert_same_front(&run, &embedded_run(bins!(), &dir, &cfg, 2));

    // Started again after the end (a pod restarted late): nothing to do, and success.
    let mut third = train_or_resume(&run, &common);
    third.assert_success(limit);
    assert!(third.output().contains("nothing to resume"), "{}", third.dump());
}

/// `srun` and `scontrol` stand-ins, and `gprl`/`gprl-worker` as this crate's builds, in `dir/bin`.
fn slurm_shims(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).expect("shim dir");
    // srun: drops its own options, records the step's PID, and becomes the step, so a signal sent to the `srun`
    // the batch script started reaches the command as real srun forwards it.
    write(
        &bin,
        "srun",
        "#!/bin/bash\n\
         while [ $# -gt 0 ]; do\n\
           case $1 in\n\
             -w|-x) shift 2 ;;\n\
             -*) shift ;;\n\
             *) break ;;\n\
           esac\n\
         done\n\
         echo $$ >> \"$SHIM_PIDS\"\n\
         exec \"$@\"\n",
    );
    write(
        &bin,
        "scontrol",
        "#!/bin/bash\n\
         case $1 in\n\
           show) echo 127.0.0.1 ;;\n\
           requeue) echo \"$2\" >> \"$SHIM_REQUEUED\" ;;\n\
           *) echo \"scontrol stand-in: $*\" >&2; exit 1 ;;\n\
         esac\n",
    );
    for name in ["srun", "scontrol"] {
        let status = Command::new("chmod")
            .arg("+x")
            .arg(bin.join(name))
            .status()
            .expect("chmod");
        assert!(status.success());
    }
    let b = bins!();
    for (name, target) in [("gprl", b.gprl), ("gprl-worker", b.worker)] {
        let _ = std::fs::remove_file(bin.join(name));
        std::os::unix::fs::symlink(target, bin.join(name)).expect("symlink");
    }
    bin
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Runs deploy/slurm/gprl-train.sbatch as a two-node job would, with the stand-ins first on PATH.
fn sbatch(dir: &Path, bin: &Path, restart: u32) -> Proc {
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let mut cmd = Command::new("bash");
    cmd.arg(deploy_dir().join("slurm/gprl-train.sbatch"))
        .arg("CartPole-v1")
        .current_dir(dir)
        .env("PATH", path)
        .env("SLURM_JOB_ID", "4242")
        .env("SLURM_JOB_NODELIST", "node[1-2]")
        .env("SLURM_JOB_NUM_NODES", "2")
        .env("SLURM_RESTART_COUNT", restart.to_string())
        .env("GPRL_RUN_DIR", dir.join("run"))
        .env("GPRL_CONFIG", dir.join("run.toml"))
        .env("GPRL_PORT", free_port().to_string())
        .env("SHIM_PIDS", dir.join("pids"))
        .env("SHIM_REQUEUED", dir.join("requeued"));
    Proc::spawn("gprl-train.sbatch", cmd)
}

/// Kills what the srun stand-in started and is still running: the PIDs it recorded, each only while it is still
/// this crate's `gprl` or `gprl-worker` (a PID whose step exited may have been reused by another process).
fn kill_steps(dir: &Path) {
    for pid in std::fs::read_to_string(dir.join("pids"))
        .unwrap_or_default()
        .split_whitespace()
    {
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        if String::from_utf8_lossy(&cmdline).contains("e2e-gprl") {
            let _ = Command::new("kill").args(["-KILL", pid]).output();
        }
    }
    let _ = std::fs::remove_file(dir.join("pids"));
}

#[test]
fn slurm_time_limit_checkpoints_requeues_and_the_next_job_resumes() {
    let _serial = serial();
    let dir = scratch(env!("CARGO_TARGET_TMPDIR"), "deploy-slurm");
    let cfg = write(&dir, "run.toml", LONG_CARTPOLE);
    let bin = slurm_shims(&dir);
    let limit = Duration::from_secs(120);

    let mut job = sbatch(&dir, &bin, 0);
    job.wait_for_line("gen 5/300", Duration::from_secs(60));
    // What `#SBATCH --signal=B:USR1@300` does before the time limit.
    job.signal("USR1");
    let status = job.wait(limit);
    kill_steps(&dir);
    let log = job.output();
    assert_eq!(
        status.code(),
        Some(130),
        "the coordinator did not stop on the signal\n{log}"
    );
    assert!(log.contains("time limit near"), "{log}");
    let requeued = std::fs::read_to_string(dir.join("requeued")).unwrap_or_default();
    assert_eq!(requeued.trim(), "4242", "the job was not requeued\n{log}");
    let run = dir.join("run");
    assert!(
        run.join("checkpoint.json").is_file() && !run.join("policy.json").exists(),
        "{log}"
    );
    let token = std::fs::read_to_string(dir.join("run.token")).expect("token");
    let address = std::fs::read_to_string(dir.join("run.address")).expect("the address file");
    assert!(address.starts_with("http://127.0.0.1:"), "{address}");

    // The requeued job: same job id, same run directory and token.
    let mut next = sbatch(&dir, &bin, 1);
    let status = next.wait(limit);
    kill_steps(&dir);
    let log = next.output();
    assert!(status.success(), "the requeued job failed: {status}\n{log}");
    assert!(log.contains("resuming"), "{log}");
    assert_eq!(
        std::fs::read_to_string(dir.join("requeued")).unwrap().trim(),
        "4242",
        "requeued twice"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("run.token")).unwrap(),
        token,
        "the token changed"
    );
    assert_same_front(&run, &embedded_run(bins!(), &dir, &cfg, 2));
}
