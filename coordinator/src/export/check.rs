//! `gprl export --check`: runs the exported code and compares its actions with the VM's, bit for bit.
//!
//! The observations ([`observations`]) are those the policy meets in real episodes of its environment (run
//! here with gprl's native copy and the VM, recorded before each step), then the same observations scaled by
//! powers of ten (which reach the protected operators' thresholds and overflow), then one observation per
//! dimension and special value (signed zeros, the thresholds and their neighbours, huge and tiny numbers,
//! infinities, NaN). An environment gprl has no native copy of gets random observations instead of episodes.
//!
//! For each language whose toolchain is installed (`python3`, `cc`, `rustc`, or the commands named by
//! `GPRL_PYTHON`, `GPRL_CC`, `GPRL_RUSTC`) a small harness reads the observations as the hex bits of each
//! double, calls the exported `policy` and prints the action: the index, or the hex bits of each float32
//! (the Python harness also refuses a value that is not a float32, so a wider result cannot pass by being
//! rounded on output). Every action must equal the VM's action exactly; the first difference is reported
//! with the observation and both actions. A missing toolchain is reported and its language skipped.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use gprl_core::action::map_action;
use gprl_core::bytecode::{ActionKind, Vm};
use gprl_core::envs::{self, Action};
use gprl_core::rng::{derive_seed, rng_from_seed, uniform};

use super::{Exportable, Lang};

/// Observations from episodes `check` uses by default.
pub const DEFAULT_OBSERVATIONS: usize = 3000;

/// How long one compile or run may take before it is killed and reported.
const TOOL_TIMEOUT: Duration = Duration::from_secs(300);

/// Domain of the episode seeds the check runs (distinct from training and test seeds).
const CHECK_DOMAIN: u64 = 0x6578_706f_7274; // "export"

/// Doubles that sit on or beside the edges of the protected operators and the float32 mapping.
const SPECIALS: [f64; 20] = [
    0.0,
    -0.0,
    1e-4,
    -1e-4,
    1.0000000000000002e-4,
    1e-5,
    -1e-5,
    32.0,
    -32.0,
    31.999999999999996,
    1e300,
    -1e300,
    3.4028235677973366e38,
    3.4028234663852886e38,
    1e-320,
    5e-324,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::NAN,
    -1.5,
];

/// The observations the check runs, and where they came from.
#[derive(Clone, Debug)]
pub struct Observations {
    /// One observation per row.
    pub rows: Vec<Vec<f64>>,
    /// Where they came from, for the report.
    pub source: String,
}

/// Up to `from_episodes` observations from episodes of the policy's environment (random ones for an
/// environment with no native copy), then the scaled and special ones (see the module doc).
pub fn observations(x: &Exportable, from_episodes: usize) -> Observations {
    let dim = x.env.obs_dim();
    let mut rows = Vec::new();
    let native = envs::make(&x.env.id).ok().filter(|e| e.spec() == &x.env);
    let source = match native {
        Some(mut env) => {
            let mut vm = Vm::new(&x.program);
            let space = env.spec().action.bounds_only();
            let mut outputs = vec![0.0; vm.n_outputs()];
            let mut scratch = Vec::new();
            let mut obs = vec![0.0; dim];
            let mut episodes = 0u64;
            // Every episode adds at least one observation, so this ends.
            while rows.len() < from_episodes {
                env.reset(derive_seed(&[CHECK_DOMAIN, episodes]), &mut obs);
                episodes += 1;
                loop {
                    rows.push(obs.clone());
                    vm.eval(&obs, &mut outputs);
                    let action = map_action(vm.action_kind(), &outputs, &space, &mut scratch);
                    let step = env.step(action, &mut obs);
                    if step.terminated || step.truncated || rows.len() >= from_episodes {
                        break;
                    }
                }
            }
            format!("{} from {episodes} episodes of {}", rows.len(), x.env.id)
        }
        None => {
            let mut rng = rng_from_seed(derive_seed(&[CHECK_DOMAIN]));
            rows.extend((0..from_episodes).map(|_| (0..dim).map(|_| uniform(&mut rng, -3.0, 3.0)).collect()));
            format!(
                "{} random ones in [-3, 3] (gprl has no native copy of {} {} {} to run episodes of)",
                rows.len(),
                x.env.id,
                x.env.implementation,
                x.env.version
            )
        }
    };
    let recorded = rows.len();
    let scales = [1e-6, 1e-4, 1e-2, 1e2, 1e4, 1e8, 1e40, 1e200];
    let scaled: Vec<Vec<f64>> = rows
        .iter()
        .take(1000)
        .enumerate()
        .map(|(j, r)| r.iter().map(|v| v * scales[j % scales.len()]).collect())
        .collect();
    let n_scaled = scaled.len();
    rows.extend(scaled);
    for &s in &SPECIALS {
        rows.push(vec![s; dim]);
        for d in 0..dim {
            let mut r = vec![0.0; dim];
            r[d] = s;
            rows.push(r);
        }
    }
    Observations {
        source: format!(
            "{source}; {n_scaled} of them scaled by powers of ten; {} with special values",
            rows.len() - recorded - n_scaled
        ),
        rows,
    }
}

/// The VM's action for each observation, in the harnesses' text form.
pub fn vm_actions(x: &Exportable, rows: &[Vec<f64>]) -> Vec<String> {
    let mut vm = Vm::new(&x.program);
    let space = x.env.action.bounds_only();
    let mut outputs = vec![0.0; vm.n_outputs()];
    let mut scratch = Vec::new();
    rows.iter()
        .map(|obs| {
            vm.eval(obs, &mut outputs);
            match map_action(vm.action_kind(), &outputs, &space, &mut scratch) {
                Action::Discrete(a) => a.to_string(),
                Action::Continuous(v) => v
                    .iter()
                    .map(|f| format!("{:08x}", f.to_bits()))
                    .collect::<Vec<_>>()
                    .join(" "),
            }
        })
        .collect()
}

/// An action in the harnesses' text form, for people: float32 values with their bits (anything else as it is).
fn readable_action(text: &str) -> String {
    let bits: Option<Vec<u32>> = text
        .split(' ')
        .map(|h| {
            if h.len() == 8 {
                u32::from_str_radix(h, 16).ok()
            } else {
                None
            }
        })
        .collect();
    match bits {
        Some(bits) => {
            let dims: Vec<String> = bits
                .iter()
                .map(|&b| format!("{:?} (0x{b:08x})", f32::from_bits(b)))
                .collect();
            format!("[{}]", dims.join(", "))
        }
        None => text.to_string(),
    }
}

/// What checking one language found.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Its toolchain is not installed.
    Skipped(String),
    /// The code did not compile or run; the tool's message.
    Failed(String),
    /// Every action was identical.
    Identical {
        /// Observations checked.
        checked: usize,
    },
    /// An action differed.
    Mismatch {
        /// Observations checked.
        checked: usize,
        /// Index of the first observation whose action differs.
        index: usize,
        /// That observation.
        observation: Vec<f64>,
        /// The VM's action.
        vm: String,
        /// The exported code's action.
        exported: String,
    },
}

impl Outcome {
    /// True when the language was checked and every action was identical.
    pub fn passed(&self) -> bool {
        matches!(self, Outcome::Identical { .. })
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Skipped(why) => write!(f, "skipped: {why}"),
            Outcome::Failed(why) => write!(f, "FAILED: {why}"),
            Outcome::Identical { checked } => write!(f, "checked {checked} observations: all actions identical"),
            Outcome::Mismatch {
                checked,
                index,
                observation,
                vm,
                exported,
            } => write!(
                f,
                "checked {checked} observations: MISMATCH at observation #{index} {observation:?}: the VM gives {}, \
                 the exported code {}",
                readable_action(vm),
                readable_action(exported)
            ),
        }
    }
}

/// The command that runs a language's toolchain: the environment variable's value, or the usual name.
pub fn tool(lang: Lang) -> String {
    let (var, default) = match lang {
        Lang::Python => ("GPRL_PYTHON", "python3"),
        Lang::C => ("GPRL_CC", "cc"),
        Lang::Rust => ("GPRL_RUSTC", "rustc"),
        Lang::Latex => ("", ""),
    };
    std::env::var(var)
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| default.to_string())
}

/// Checks `code` (the exported file's text, in `lang`) against the VM on `obs`, working in `work` (a
/// directory of its own, created and left for the caller to remove).
pub fn check(x: &Exportable, lang: Lang, code: &str, obs: &Observations, work: &Path) -> Outcome {
    match run_harness(x, lang, code, obs, work) {
        Err(outcome) => outcome,
        Ok(lines) => compare(&vm_actions(x, &obs.rows), &lines, &obs.rows),
    }
}

/// Compares the exported code's output lines with the VM's actions.
pub fn compare(vm: &[String], got: &[String], rows: &[Vec<f64>]) -> Outcome {
    let checked = vm.len().min(got.len());
    for (index, want) in vm.iter().enumerate() {
        let exported = got.get(index).cloned().unwrap_or_else(|| "(no output)".to_string());
        if &exported != want {
            return Outcome::Mismatch {
                checked,
                index,
                observation: rows[index].clone(),
                vm: want.clone(),
                exported,
            };
        }
    }
    if got.len() > vm.len() {
        return Outcome::Failed(format!(
            "the harness printed {} actions for {} observations",
            got.len(),
            vm.len()
        ));
    }
    Outcome::Identical { checked }
}

/// Writes the code and its harness into `work`, builds and runs it; the output lines, or the outcome that
/// ends the check early.
fn run_harness(
    x: &Exportable,
    lang: Lang,
    code: &str,
    obs: &Observations,
    work: &Path,
) -> Result<Vec<String>, Outcome> {
    let io = |what: &str, e: std::io::Error| Outcome::Failed(format!("{what} in {}: {e}", work.display()));
    std::fs::create_dir_all(work).map_err(|e| io("cannot create the work directory", e))?;
    let obs_file = work.join("observations.txt");
    let text: String = obs
        .rows
        .iter()
        .map(|r| {
            let mut line = r
                .iter()
                .map(|v| format!("{:016x}", v.to_bits()))
                .collect::<Vec<_>>()
                .join(" ");
            line.push('\n');
            line
        })
        .collect();
    std::fs::write(&obs_file, text).map_err(|e| io("cannot write the observations", e))?;
    let program = tool(lang);
    if let Err(e) = Command::new(&program)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        return Err(Outcome::Skipped(format!("`{program}` not found ({e})")));
    }
    let n = x.env.obs_dim();
    let m = x.program.outputs.len();
    let continuous = x.program.action == ActionKind::Continuous;
    let run = match lang {
        Lang::Python => {
            let policy = work.join("policy.py");
            std::fs::write(&policy, code).map_err(|e| io("cannot write the code", e))?;
            let harness = work.join("harness.py");
            std::fs::write(&harness, PY_HARNESS).map_err(|e| io("cannot write the harness", e))?;
            let mut c = Command::new(&program);
            c.arg(&harness).arg(&policy).arg(&obs_file);
            c
        }
        Lang::C => {
            std::fs::write(work.join("policy.c"), code).map_err(|e| io("cannot write the code", e))?;
            let harness = work.join("harness.c");
            std::fs::write(&harness, c_harness(n, m, continuous)).map_err(|e| io("cannot write the harness", e))?;
            let exe = work.join("harness-c");
            let mut cc = Command::new(&program);
            cc.args(super::c::CFLAGS).arg(&harness).arg("-o").arg(&exe).arg("-lm");
            run_tool(cc, work, "compile")?;
            let mut c = Command::new(&exe);
            c.arg(&obs_file);
            c
        }
        Lang::Rust => {
            std::fs::write(work.join("policy.rs"), code).map_err(|e| io("cannot write the code", e))?;
            let harness = work.join("harness.rs");
            std::fs::write(&harness, rust_harness(n, continuous)).map_err(|e| io("cannot write the harness", e))?;
            let exe = work.join("harness-rust");
            let mut rc = Command::new(&program);
            rc.args(["--edition", "2021", "-O", "--cap-lints", "allow"])
                .arg(&harness)
                .arg("-o")
                .arg(&exe);
            run_tool(rc, work, "compile")?;
            let mut c = Command::new(&exe);
            c.arg(&obs_file);
            c
        }
        Lang::Latex => return Err(Outcome::Failed("LaTeX is a formula, not code".to_string())),
    };
    let stdout = run_tool(run, work, "run")?;
    Ok(stdout.lines().map(str::to_string).collect())
}

/// Runs a command with its output in files of `work` (no pipe to fill), killed after [`TOOL_TIMEOUT`]; its
/// stdout, or a failure with its stderr.
fn run_tool(mut cmd: Command, work: &Path, what: &str) -> Result<String, Outcome> {
    let out_path: PathBuf = work.join(format!("{what}.stdout"));
    let err_path: PathBuf = work.join(format!("{what}.stderr"));
    let failed = |m: String| Outcome::Failed(m);
    let out =
        std::fs::File::create(&out_path).map_err(|e| failed(format!("cannot create {}: {e}", out_path.display())))?;
    let err =
        std::fs::File::create(&err_path).map_err(|e| failed(format!("cannot create {}: {e}", err_path.display())))?;
    let shown = format!("{cmd:?}");
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| failed(format!("cannot {what} ({shown}): {e}")))?;
    let start = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) if start.elapsed() < TOOL_TIMEOUT => std::thread::sleep(Duration::from_millis(5)),
            Ok(None) => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(failed(format!(
                    "{what} took more than {} s: {shown}",
                    TOOL_TIMEOUT.as_secs()
                )));
            }
            Err(e) => return Err(failed(format!("cannot wait for {shown}: {e}"))),
        }
    };
    let stdout = std::fs::read_to_string(&out_path).unwrap_or_default();
    if !status.success() {
        let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
        let tail: String = stderr
            .lines()
            .rev()
            .take(20)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n");
        return Err(failed(format!("{what} failed ({status}): {shown}\n{tail}")));
    }
    Ok(stdout)
}

/// The Python harness: `harness.py POLICY.py OBSERVATIONS`.
const PY_HARNESS: &str = r#"import importlib.util
import struct
import sys

spec = importlib.util.spec_from_file_location("exported_policy", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
lines = []
with open(sys.argv[2]) as f:
    for line in f:
        obs = [struct.unpack(">d", bytes.fromhex(h))[0] for h in line.split()]
        action = module.policy(obs)
        if isinstance(action, list):
            dims = []
            for v in action:
                packed = struct.pack(">f", v)
                same = struct.unpack(">f", packed)[0]
                # A value that is not a float32 would be rounded here: print it as it is instead.
                dims.append(packed.hex() if same == v or (same != same and v != v) else "not-a-float32:" + repr(v))
            lines.append(" ".join(dims))
        elif type(action) is int:
            lines.append(str(action))
        else:
            lines.append("not-an-int:" + repr(action))
sys.stdout.write("".join(l + "\n" for l in lines))
"#;

/// The C harness for `n` inputs and `m` outputs.
fn c_harness(n: usize, m: usize, continuous: bool) -> String {
    let call = if continuous {
        format!(
            "float a[{m}];\n        policy(obs, a);\n        for (int j = 0; j < {m}; j++) {{\n            uint32_t u;\n            memcpy(&u, &a[j], 4);\n            printf(j ? \" %08x\" : \"%08x\", (unsigned)u);\n        }}\n        printf(\"\\n\");"
        )
    } else {
        "printf(\"%d\\n\", policy(obs));".to_string()
    };
    format!(
        r#"#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "policy.c"

int main(int argc, char **argv)
{{
    if (argc != 2) return 2;
    FILE *f = fopen(argv[1], "r");
    if (!f) return 2;
    char tok[64];
    double obs[{n}];
    for (;;) {{
        for (int i = 0; i < {n}; i++) {{
            if (fscanf(f, "%63s", tok) != 1) return i == 0 ? 0 : 3;
            uint64_t u = strtoull(tok, NULL, 16);
            memcpy(&obs[i], &u, 8);
        }}
        {call}
    }}
}}
"#
    )
}

/// The Rust harness for `n` inputs.
fn rust_harness(n: usize, continuous: bool) -> String {
    let print = if continuous {
        "a.iter().map(|x| format!(\"{:08x}\", x.to_bits())).collect::<Vec<_>>().join(\" \")"
    } else {
        "a.to_string()"
    };
    format!(
        r#"#[path = "policy.rs"]
mod policy;

fn main() {{
    let path = std::env::args().nth(1).expect("observations file");
    let text = std::fs::read_to_string(path).expect("observations readable");
    let mut out = String::new();
    for line in text.lines() {{
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|h| f64::from_bits(u64::from_str_radix(h, 16).expect("hex")))
            .collect();
        let obs: [f64; {n}] = v.try_into().expect("{n} values per line");
        let a = policy::policy(&obs);
        out.push_str(&{print});
        out.push('\n');
    }}
    print!("{{out}}");
}}
"#
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_difference_is_reported_with_both_actions() {
        let rows = vec![vec![1.0], vec![2.0], vec![3.0]];
        let vm: Vec<String> = ["0", "1", "3f800000"].map(String::from).to_vec();
        assert_eq!(compare(&vm, &vm, &rows), Outcome::Identical { checked: 3 });
        let got: Vec<String> = ["0", "1", "3f800001"].map(String::from).to_vec();
        let m = compare(&vm, &got, &rows);
        assert!(!m.passed());
        let text = m.to_string();
        assert!(
            text.contains("#2 [3.0]") && text.contains("1.0 (0x3f800000)") && text.contains("1.0000001 (0x3f800001)"),
            "{text}"
        );
        // Too few lines: the first missing one is the difference.
        let short = compare(&vm, &got[..1], &rows);
        assert!(short.to_string().contains("(no output)"), "{short}");
    }
}
