//! `gprl._core`: the Rust half of the `gprl` Python package. Thin: each function here is a call into the
//! coordinator's library (`gprl-coordinator`), so a run started from Python is the run `gprl train` makes — the
//! same parser, configuration, engine, evaluators and files — and a policy called from Python runs on the VM the
//! workers run. The Python half (`python/gprl/`) gives these their API: keywords, objects, progress, workers.
//!
//! The boundary: arguments come in as the command line's words (`start_train`, `cli_main`), as policy files'
//! JSON text, or as raw little-endian float64 bytes (observations); what goes back is text, bytes, or plain
//! tuples. The one exception is [`StepVm`], called once per environment step by the Python worker's simulation
//! processes: a program's bytes in, then a list of floats in and out per call. Errors are [`GprlError`] with
//! the coordinator's own message.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::Duration;

use clap::Parser;
use gprl_coordinator::cli::{self, Cli, Command, Ended, Host};
use gprl_coordinator::console::{self, Stream};
use gprl_coordinator::distributed::EnvRequest;
use gprl_coordinator::export::{self, Exportable, Lang, check};
use gprl_coordinator::output::policy::PolicyFile;
use gprl_coordinator::placement::{EvaluatorOptions, evaluator_for};
use gprl_coordinator::session::StopFlag;
use gprl_core::action::map_action;
use gprl_core::bytecode::vm::Vm;
use gprl_core::bytecode::{ActionKind, Limits, Program};
use gprl_core::envs::{self, Action, EnvSpec};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyList};

pyo3::create_exception!(
    gprl,
    GprlError,
    PyRuntimeError,
    "An error of gprl's core: a configuration it refuses, a run that cannot go on, a policy file that does not \
     match itself. The message is the `gprl` command's."
);

/// The error of the coordinator as [`GprlError`], with its causes (`{:#}`).
fn gprl_err(e: impl std::fmt::Display) -> PyErr {
    GprlError::new_err(e.to_string())
}

/// Whether a [`Training`] is running in this process: the console has one redirect, so one at a time.
static TRAINING: AtomicBool = AtomicBool::new(false);

/// A `gprl train` running on a thread of its own, its console lines queued for Python to show.
#[pyclass(module = "gprl._core")]
struct Training {
    /// Set by [`Training::stop`]: the run checkpoints and stops at its next batch.
    stop: StopFlag,
    /// The console's lines, `(stream, text)` with stream 0 stdout, 1 stderr, 2 the status line.
    lines: Mutex<Receiver<(u8, String)>>,
    /// The run's thread until [`Training::join`] took it: the outcome, or the error's text.
    thread: Mutex<Option<JoinHandle<Result<Ended, String>>>>,
}

/// Clears [`TRAINING`] and the console's redirect when the run's thread ends, however it ends.
struct TrainingSlot;

impl Drop for TrainingSlot {
    fn drop(&mut self) {
        console::redirect(None);
        TRAINING.store(false, Ordering::SeqCst);
    }
}

#[pymethods]
impl Training {
    /// Waits up to `timeout` seconds for console lines and returns those queued (none when the run has ended
    /// and every line was taken).
    fn poll(&self, py: Python<'_>, timeout: f64) -> Vec<(u8, String)> {
        py.detach(|| {
            let lines = self.lines.lock().unwrap_or_else(|p| p.into_inner());
            let mut out = Vec::new();
            match lines.recv_timeout(Duration::from_secs_f64(timeout.clamp(0.0, 60.0))) {
                Ok(line) => out.push(line),
                Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => return out,
            }
            while let Ok(line) = lines.try_recv() {
                out.push(line);
            }
            out
        })
    }

    /// Whether the run's thread has ended (its lines may still be queued).
    fn done(&self) -> bool {
        self.thread
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .as_ref()
            .is_none_or(JoinHandle::is_finished)
    }

    /// Asks the run to stop at its next batch, with a checkpoint (what Ctrl-C does to `gprl train`).
    fn stop(&self) {
        self.stop.stop();
    }

    /// Waits for the run's end: `("finished", dir, None)`, `("stopped", dir, generation)` or `("printed",
    /// None, None)`; a failed run raises [`GprlError`] with `gprl train`'s message.
    fn join(&self, py: Python<'_>) -> PyResult<(String, Option<String>, Option<u32>)> {
        let handle = self.thread.lock().unwrap_or_else(|p| p.into_inner()).take();
        let Some(handle) = handle else {
            return Err(PyRuntimeError::new_err("this training was already joined"));
        };
        let ended = py
            .detach(|| handle.join())
            .map_err(|_| GprlError::new_err("the training thread panicked"))?
            .map_err(GprlError::new_err)?;
        let path = |p: std::path::PathBuf| Some(p.display().to_string());
        Ok(match ended {
            Ended::Printed => ("printed".into(), None, None),
            Ended::Finished(dir) => ("finished".into(), path(dir), None),
            Ended::Stopped { dir, generation, .. } => ("stopped".into(), path(dir), generation),
        })
    }
}

/// Starts `gprl train ARGS…` on a thread: `args` are the words after `train`, parsed by the command's own
/// parser (its errors raise `ValueError` with clap's text). Its console goes to the returned [`Training`].
#[pyfunction]
fn start_train(args: Vec<String>) -> PyResult<Training> {
    let words = ["gprl".to_string(), "train".to_string()].into_iter().chain(args);
    let cli = Cli::try_parse_from(words).map_err(|e| PyValueError::new_err(e.render().to_string()))?;
    let Command::Train(train) = cli.command else {
        return Err(PyRuntimeError::new_err("not a train command"));
    };
    if TRAINING.swap(true, Ordering::SeqCst) {
        return Err(GprlError::new_err(
            "a gprl.train is already running in this process (one at a time: they share the console)",
        ));
    }
    let (tx, rx) = mpsc::channel();
    let tx = Mutex::new(tx);
    console::redirect(Some(Box::new(move |stream, text| {
        let code = match stream {
            Stream::Out => 0,
            Stream::Err => 1,
            Stream::Status => 2,
        };
        let _ = tx
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .send((code, text.to_string()));
    })));
    cli::init_tracing();
    let stop = StopFlag::new();
    let host = Host {
        stop: stop.clone(),
        signals: false,
        status_line: true,
    };
    let slot = TrainingSlot;
    let thread = std::thread::Builder::new()
        .name("gprl-train".into())
        .spawn(move || {
            let _slot = slot;
            cli::run_hosted(train, host).map_err(|e| format!("{e:#}"))
        })
        .map_err(|e| GprlError::new_err(format!("cannot start the training thread: {e}")))?;
    Ok(Training {
        stop,
        lines: Mutex::new(rx),
        thread: Mutex::new(Some(thread)),
    })
}

/// The `gprl` command: `argv` as `sys.argv` gives it (program name first); returns the exit status. The
/// package's `gprl` entry point.
#[pyfunction]
fn cli_main(py: Python<'_>, argv: Vec<String>) -> u8 {
    py.detach(|| cli::main_with(argv))
}

/// A policy's program, ready to run on the VM the workers run, with its environment's action space.
#[pyclass(module = "gprl._core", frozen)]
struct Policy {
    /// The validated program.
    program: Program,
    /// The environment it fits.
    env: EnvSpec,
}

impl Policy {
    /// Runs `f(row, outputs)` for each row of `obs`, little-endian float64 values, `n_inputs` per row.
    fn each_row(&self, obs: &[u8], mut f: impl FnMut(&[f64], &[f64])) -> PyResult<()> {
        let n_in = usize::from(self.program.n_inputs);
        let row_bytes = 8 * n_in;
        if n_in == 0 || !obs.len().is_multiple_of(row_bytes) {
            return Err(PyValueError::new_err(format!(
                "observations of {} take {n_in} values each; got {} bytes of float64",
                self.env.id,
                obs.len()
            )));
        }
        let mut vm = Vm::new(&self.program);
        let mut row = vec![0.0; n_in];
        let mut out = vec![0.0; vm.n_outputs()];
        for chunk in obs.chunks_exact(row_bytes) {
            for (v, b) in row.iter_mut().zip(chunk.chunks_exact(8)) {
                *v = f64::from_le_bytes(b.try_into().expect("8 bytes"));
            }
            vm.eval(&row, &mut out);
            f(&row, &out);
        }
        Ok(())
    }
}

#[pymethods]
impl Policy {
    /// Observation values the program reads.
    #[getter]
    fn n_inputs(&self) -> usize {
        usize::from(self.program.n_inputs)
    }

    /// Output registers it writes.
    #[getter]
    fn n_outputs(&self) -> usize {
        self.program.outputs.len()
    }

    /// How the outputs become an action: `discrete2`, `discrete_n` or `continuous`.
    #[getter]
    fn action_kind(&self) -> &'static str {
        self.program.action.name()
    }

    /// The program's outputs for rows of float64 observations: `n_outputs` float64 per row.
    fn outputs<'py>(&self, py: Python<'py>, obs: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let mut bytes = Vec::with_capacity(obs.len());
        self.each_row(obs, |_, out| {
            for v in out {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        })?;
        Ok(PyBytes::new(py, &bytes))
    }

    /// The actions the environment receives, as the workers map them (docs/bytecode.md): one int64 per row for
    /// a discrete space, `n_outputs` float32 (clipped to the bounds) for a box.
    fn actions<'py>(&self, py: Python<'py>, obs: &[u8]) -> PyResult<Bound<'py, PyBytes>> {
        let mut bytes = Vec::with_capacity(obs.len());
        let mut scratch = Vec::new();
        let kind: ActionKind = self.program.action;
        self.each_row(obs, |_, out| {
            match map_action(kind, out, &self.env.action, &mut scratch) {
                Action::Discrete(a) => bytes.extend_from_slice(&i64::from(a).to_le_bytes()),
                Action::Continuous(values) => {
                    for v in values.iter() {
                        bytes.extend_from_slice(&v.to_le_bytes());
                    }
                }
            }
        })?;
        Ok(PyBytes::new(py, &bytes))
    }
}

/// The program of a policy file's JSON text, verified against its genome as `gprl eval` does.
#[pyfunction]
fn policy_from_file(json: &str) -> PyResult<Policy> {
    let file: PolicyFile = serde_json::from_str(json).map_err(|e| gprl_err(format!("not a policy file: {e}")))?;
    let bytes = file.verify().map_err(gprl_err)?;
    let program = Program::decode(&bytes, &Limits::default()).map_err(gprl_err)?;
    gprl_core::episode::check_fits(&program, &file.env).map_err(gprl_err)?;
    Ok(Policy { program, env: file.env })
}

/// The program of a front member: its bytecode (hex) and its run's environment (the `env` of its
/// `policy.json`, as JSON text).
#[pyfunction]
fn policy_from_bytecode(bytecode: &str, env_json: &str) -> PyResult<Policy> {
    let (program, env) = program_and_env(bytecode, env_json)?;
    Ok(Policy { program, env })
}

/// A validated program fitting the environment in `env_json`.
fn program_and_env(bytecode: &str, env_json: &str) -> PyResult<(Program, EnvSpec)> {
    let env: EnvSpec = serde_json::from_str(env_json).map_err(|e| gprl_err(format!("not an environment: {e}")))?;
    let bytes = hex::decode(bytecode).map_err(|e| gprl_err(format!("bytecode is not hex: {e}")))?;
    let program = Program::decode(&bytes, &Limits::default()).map_err(gprl_err)?;
    gprl_core::episode::check_fits(&program, &env).map_err(gprl_err)?;
    Ok((program, env))
}

/// What `gprl export` exports: a policy file (`json`), or else a front member (`bytecode`, `env_json`,
/// `formula`).
fn exportable(json: Option<&str>, member: Option<(&str, &str, &str)>) -> PyResult<Exportable> {
    match (json, member) {
        (Some(json), _) => {
            let file: PolicyFile =
                serde_json::from_str(json).map_err(|e| gprl_err(format!("not a policy file: {e}")))?;
            Exportable::from_policy(&file).map_err(gprl_err)
        }
        (None, Some((bytecode, env_json, formula))) => {
            let (program, env) = program_and_env(bytecode, env_json)?;
            Exportable::from_program(program, env, formula.to_string()).map_err(gprl_err)
        }
        (None, None) => Err(PyValueError::new_err("nothing to export")),
    }
}

/// `gprl export --lang LANG` of a policy file's JSON text (or of a front member): the same source.
#[pyfunction]
#[pyo3(signature = (lang, json=None, member=None))]
fn export_source(lang: &str, json: Option<&str>, member: Option<(String, String, String)>) -> PyResult<String> {
    let lang: Lang = lang.parse().map_err(|e| PyValueError::new_err(format!("{e}")))?;
    let member = member.as_ref().map(|(b, e, f)| (b.as_str(), e.as_str(), f.as_str()));
    export::export(&exportable(json, member)?, lang).map_err(gprl_err)
}

/// `gprl export --check --lang LANG`: runs `source` (the export) with the installed toolchain on `observations`
/// observations and compares its actions with the VM's. Returns `(passed, skipped, report)`.
#[pyfunction]
#[pyo3(signature = (lang, source, observations, json=None, member=None))]
fn export_check(
    py: Python<'_>,
    lang: &str,
    source: &str,
    observations: usize,
    json: Option<&str>,
    member: Option<(String, String, String)>,
) -> PyResult<(bool, bool, String)> {
    let lang: Lang = lang.parse().map_err(|e| PyValueError::new_err(format!("{e}")))?;
    if lang == Lang::Latex {
        return Err(PyValueError::new_err(
            "check runs code: LaTeX is a formula (check python, c or rust)",
        ));
    }
    let member = member.as_ref().map(|(b, e, f)| (b.as_str(), e.as_str(), f.as_str()));
    let x = exportable(json, member)?;
    py.detach(|| {
        let obs = check::observations(&x, observations.max(1));
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let work = std::env::temp_dir().join(format!("gprl-py-export-check-{}-{nanos}", std::process::id()));
        let outcome = check::check(&x, lang, source, &obs, &work);
        let _ = std::fs::remove_dir_all(&work);
        let skipped = matches!(outcome, check::Outcome::Skipped(_));
        let report = format!(
            "{}: {} observations ({}); {lang} ({}): {outcome}",
            x.env.id,
            obs.rows.len(),
            obs.source,
            check::tool(lang)
        );
        Ok((outcome.passed(), skipped, report))
    })
}

/// `gprl eval` of policy `policy_id` (its bytecode in hex) on gprl's native copy of its environment (the
/// environment's JSON), in `threads` threads (`None`: one per core): `(mean, std, episodes, rejected, steps,
/// seconds)`.
#[pyfunction]
#[pyo3(signature = (bytecode, env_json, policy_id, episodes, seed, threads=None))]
fn evaluate_native(
    py: Python<'_>,
    bytecode: &str,
    env_json: &str,
    policy_id: u64,
    episodes: u64,
    seed: u64,
    threads: Option<usize>,
) -> PyResult<(f64, f64, u64, u64, u64, f64)> {
    let (program, env) = program_and_env(bytecode, env_json)?;
    if episodes == 0 {
        return Err(PyValueError::new_err("episodes must be at least 1"));
    }
    py.detach(|| {
        let opts = EvaluatorOptions {
            threads,
            distributed: None,
        };
        let stop = StopFlag::new();
        let (env, evaluator) = evaluator_for(&opts, EnvRequest::Known(&env), &stop).map_err(gprl_err)?;
        let e = cli::evaluate(policy_id, program.encode(), &env, evaluator.as_ref(), episodes, seed)
            .map_err(|e| gprl_err(format!("{e:#}")))?;
        Ok((
            e.stats.mean,
            e.stats.std(),
            e.stats.episodes(),
            e.stats.rejected,
            e.steps,
            e.seconds,
        ))
    })
}

/// The seed of test episode `episode` of policy `policy_id` in a stream seeded `seed` (what `gprl eval`
/// gives each episode).
#[pyfunction]
fn test_seed(seed: u64, policy_id: u64, episode: u64) -> u64 {
    gprl_engine::seeds::test_seed(seed, policy_id, episode)
}

/// The ids of gprl's native environments (simulated in Rust, in-process).
#[pyfunction]
fn native_ids() -> Vec<&'static str> {
    envs::NATIVE_IDS.to_vec()
}

/// The native id `id` most likely meant (a typo or another case), if any.
#[pyfunction]
fn close_native_id(id: &str) -> Option<&'static str> {
    envs::close_native_id(id)
}

/// The dotted keys of the effective configuration of `env` for `genome` (`tree` or `linear`): those
/// `gprl train --set KEY=VALUE` takes (arrays of tables, such as `schedule.steps`, as one key).
#[pyfunction]
#[pyo3(signature = (env, genome=None))]
fn config_keys(env: &str, genome: Option<&str>) -> PyResult<Vec<String>> {
    let kind = genome.and_then(gprl_engine::genome::GenomeKind::from_name);
    let cfg = gprl_engine::config::RunConfig::build_for(Some(env), kind, None, None).map_err(gprl_err)?;
    let text = cfg.to_toml().map_err(gprl_err)?;
    let table: toml::Table = text.parse().map_err(gprl_err)?;
    let mut keys = Vec::new();
    flatten("", &table, &mut keys);
    Ok(keys)
}

/// Appends the dotted keys under `table` (prefixed `prefix`) to `keys`.
fn flatten(prefix: &str, table: &toml::Table, keys: &mut Vec<String>) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&key, t, keys),
            _ => keys.push(key),
        }
    }
}

/// One program on the VM, for a Python simulation process to call once per environment step: the workers' own
/// VM (`gprl_core::bytecode::vm`) in place of compiling each new program to a Python function
/// (`gprl_py_worker.vm.compile_program`, about 125 µs a program, and most programs get one or two episodes).
///
/// The step is a method, not `__call__`: under the stable ABI a class's `__call__` goes through `tp_call` and a
/// tuple of arguments, while a method is called with `METH_FASTCALL`. `StepVm(code).run` per step costs about
/// what the compiled function does.
#[pyclass(module = "gprl._core")]
struct StepVm {
    /// The prepared program and its register file (cleared by each call where the program reads before it
    /// writes, as every VM call starts from zeroed registers).
    vm: Vm,
    /// The inputs of the current call, taken from the observation list.
    inputs: Vec<f64>,
    /// The outputs of the current call.
    outputs: Vec<f64>,
}

#[pymethods]
impl StepVm {
    /// Decodes and validates `bytecode` under the given limits (the worker's own, as its Python decoder
    /// applies them).
    #[new]
    #[pyo3(signature = (bytecode, max_instructions=Limits::DEFAULT_MAX_INSTRUCTIONS, max_inputs=Limits::DEFAULT_MAX_INPUTS))]
    fn new(bytecode: &[u8], max_instructions: usize, max_inputs: usize) -> PyResult<StepVm> {
        let limits = Limits {
            max_instructions,
            max_inputs,
        };
        let program = Program::decode(bytecode, &limits).map_err(gprl_err)?;
        let vm = Vm::new(&program);
        Ok(StepVm {
            inputs: vec![0.0; vm.n_inputs()],
            outputs: vec![0.0; vm.n_outputs()],
            vm,
        })
    }

    /// The program's outputs for one observation: a list (what the worker's observation converters give) of
    /// which the first `n_inputs` items are read, as floats
    /// (an `IndexError` if it is shorter, as the compiled function gives).
    fn run<'py>(&mut self, py: Python<'py>, x: &Bound<'py, PyList>) -> PyResult<Bound<'py, PyList>> {
        for (i, v) in self.inputs.iter_mut().enumerate() {
            *v = x.get_item(i)?.extract::<f64>()?;
        }
        self.vm.eval(&self.inputs, &mut self.outputs);
        PyList::new(py, self.outputs.iter().copied())
    }
}

/// The package's version (the workspace's).
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("GprlError", m.py().get_type::<GprlError>())?;
    m.add_class::<Training>()?;
    m.add_class::<Policy>()?;
    m.add_class::<StepVm>()?;
    for f in [
        wrap_pyfunction!(start_train, m)?,
        wrap_pyfunction!(cli_main, m)?,
        wrap_pyfunction!(policy_from_file, m)?,
        wrap_pyfunction!(policy_from_bytecode, m)?,
        wrap_pyfunction!(export_source, m)?,
        wrap_pyfunction!(export_check, m)?,
        wrap_pyfunction!(evaluate_native, m)?,
        wrap_pyfunction!(test_seed, m)?,
        wrap_pyfunction!(native_ids, m)?,
        wrap_pyfunction!(close_native_id, m)?,
        wrap_pyfunction!(config_keys, m)?,
        wrap_pyfunction!(version, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
