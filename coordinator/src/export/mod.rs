//! `gprl export`: a policy as a standalone function in Python, C or Rust that computes the action gprl's VM
//! computes, bit for bit, and its formula as LaTeX.
//!
//! The code is generated from the policy's validated bytecode (whatever the genome: tree and linear GP
//! compile to the same bytecode), lowered once to straight-line code ([`straight`]) and rendered per
//! language (`python.rs`, `c.rs`, `rust.rs`). Exactness is by construction: every operation is the IEEE
//! binary64 operation the VM runs, in the VM's order, with the protected operators, comparisons, `MIN`/`MAX`,
//! `SELECT`, skips and the action mapping (`docs/bytecode.md`) written out as the VM defines them; constants
//! print as the shortest decimal that reads back to the same double. [`check`] proves it on observations
//! from real episodes: it runs the exported code with whichever toolchains are installed and compares every
//! action with the VM's.
//!
//! The LaTeX ([`latex`]) is written from the genome instead, since it is for reading: the simplified trees of
//! tree GP, and linear GP's one-expression form or its effective code.

pub mod c;
pub mod check;
pub mod latex;
pub mod python;
pub mod readable;
pub mod rust;
pub mod straight;

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use gprl_core::bytecode::{ActionKind, Limits, Program};
use gprl_core::envs::{ActionSpace, EnvSpec};

use crate::output::policy::PolicyFile;
use gprl_engine::genome::{GenomeKind, SavedGenome};
use straight::Straight;

/// The languages `gprl export` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Lang {
    /// Python 3, standard library only.
    Python,
    /// C99 with `<math.h>`.
    C,
    /// Rust, `std` only.
    Rust,
    /// The formula as LaTeX (not code: not checkable).
    Latex,
}

/// The languages whose export is code that `--check` can run.
pub const CODE_LANGS: [Lang; 3] = [Lang::Python, Lang::C, Lang::Rust];

impl Lang {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Lang::Python => "python",
            Lang::C => "c",
            Lang::Rust => "rust",
            Lang::Latex => "latex",
        }
    }

    /// The usual file extension.
    pub fn extension(self) -> &'static str {
        match self {
            Lang::Python => "py",
            Lang::C => "c",
            Lang::Rust => "rs",
            Lang::Latex => "tex",
        }
    }
}

impl fmt::Display for Lang {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Lang {
    type Err = ExportError;

    fn from_str(s: &str) -> Result<Lang, ExportError> {
        match s.to_ascii_lowercase().as_str() {
            "python" | "py" => Ok(Lang::Python),
            "c" => Ok(Lang::C),
            "rust" | "rs" => Ok(Lang::Rust),
            "latex" | "tex" => Ok(Lang::Latex),
            _ => Err(ExportError::UnknownLang(s.to_string())),
        }
    }
}

/// Why a policy cannot be exported.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// `--lang` names no language gprl writes.
    #[error("unknown language {0:?}: gprl exports python, c, rust and latex")]
    UnknownLang(String),
    /// The policy file does not match itself (see `PolicyFile::verify`).
    #[error("the policy does not match itself: {0}")]
    Policy(#[from] crate::output::policy::PolicyError),
    /// The bytecode is not a valid program, or does not fit the environment.
    #[error("invalid bytecode: {0}")]
    Bytecode(#[from] gprl_core::bytecode::BytecodeError),
    /// LaTeX needs a genome (a program built by hand has none).
    #[error("no genome to write LaTeX from")]
    NoGenome,
    /// The policy file cannot be read.
    #[error(transparent)]
    Read(#[from] crate::output::OutputError),
}

/// The policy at `path`: a `policy.json`, or a run directory holding one.
pub fn load(path: &Path) -> Result<Exportable, ExportError> {
    let file = if path.is_dir() {
        path.join("policy.json")
    } else {
        path.to_path_buf()
    };
    let policy: PolicyFile = crate::output::read_json(&file)?;
    Exportable::from_policy(&policy)
}

/// Everything an export needs: the program that runs, its environment, and what the header says of it.
#[derive(Clone, Debug)]
pub struct Exportable {
    /// The validated program, fitting `env`.
    pub program: Program,
    /// The environment (observation names, action space and bounds).
    pub env: EnvSpec,
    /// The formula as `gprl show` prints it (one or more lines).
    pub formula: String,
    /// Further header lines: genome, test score, bytecode hash.
    pub about: Vec<String>,
    /// The formula as LaTeX, when there is a genome to write it from.
    pub latex: Option<String>,
}

impl Exportable {
    /// The policy of a `policy.json`, checked against its genome first (an edited file is refused, so the
    /// export is of what was trained and tested).
    pub fn from_policy(p: &PolicyFile) -> Result<Exportable, ExportError> {
        let bytes = p.verify()?;
        let program = Program::decode(&bytes, &Limits::default())?;
        let mut x = Exportable::from_program(program, p.env.clone(), p.formula.clone())?;
        let invalid = if p.test_invalid_episodes > 0 {
            format!(
                " ({} episodes with a non-finite return not counted)",
                p.test_invalid_episodes
            )
        } else {
            String::new()
        };
        x.about = vec![
            format!(
                "test: {:.2} ± {:.2} over {} episodes{invalid} (test seed {}); training mean {:.2} over {} episodes",
                p.test_mean, p.test_std, p.test_episodes, p.test_seed, p.train_mean, p.train_evaluations
            ),
            format!(
                "{} genome, policy #{}, complexity {}",
                p.genome_kind.as_str(),
                p.id,
                p.complexity
            ),
            format!(
                "bytecode sha256 {}",
                gprl_core::bytecode::validate::program_hash(&bytes)
            ),
        ];
        x.latex = Some(match (&p.genome_kind, &p.genome) {
            (GenomeKind::Tree, SavedGenome::Tree { team }) => {
                latex::team(&team.simplified().trees, &p.env, p.action_kind)
            }
            (_, SavedGenome::Linear { linear }) => latex::linear(linear, &p.env, p.action_kind),
            // `verify` has refused a file whose genome is not of its kind.
            (_, SavedGenome::Tree { team }) => latex::team(&team.simplified().trees, &p.env, p.action_kind),
        });
        Ok(x)
    }

    /// A program with no policy file around it (built by hand, e.g. to cover every opcode); it must be valid
    /// and fit `env`.
    pub fn from_program(program: Program, env: EnvSpec, formula: String) -> Result<Exportable, ExportError> {
        program.validate(&Limits::default())?;
        gprl_core::episode::check_fits(&program, &env)?;
        Ok(Exportable {
            program,
            env,
            formula,
            about: Vec::new(),
            latex: None,
        })
    }

    /// The header every language's file starts with, as plain lines (each language adds its comment marks).
    pub fn header(&self) -> Vec<String> {
        let env = &self.env;
        let mut lines = vec![format!(
            "gprl policy for {} ({} {}): a standalone function, no gprl needed.",
            env.id, env.implementation, env.version
        )];
        lines.push(String::new());
        lines.push("formula (as `gprl show` prints it):".to_string());
        lines.extend(self.formula.lines().map(|l| format!("    {l}")));
        lines.push(String::new());
        lines.extend(self.about.iter().cloned());
        let inputs: Vec<String> = env
            .obs_names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{i} {n}"))
            .collect();
        lines.push(format!("observation obs[i]: {}", inputs.join(", ")));
        lines.push(format!("action: {}", action_text(self.program.action, &env.action)));
        lines.push(String::new());
        lines.push(
            "Exact: this computes the action gprl's VM computes, bit for bit: IEEE binary64 arithmetic in the VM's"
                .to_string(),
        );
        lines.push(
            "order; div(a, b) is a / b unless |b| <= 1e-4 (then 10000); exp(x) is e^x unless |x| >= 32 (then"
                .to_string(),
        );
        lines.push(
            "100000); log(x) is ln|x| unless |x| <= 1e-5 (then 10000); NaN fails every test, so div(a, NaN) ="
                .to_string(),
        );
        lines.push(
            "10000, exp(NaN) = 100000, log(NaN) = 10000. sin, cos, tanh, exp and log are the C library's (same"
                .to_string(),
        );
        lines.push(
            "bits on the machine gprl ran on; another libm may differ by 1 ulp). Checked by `gprl export --check`."
                .to_string(),
        );
        lines
    }

    /// The straight-line form of the program.
    pub fn straight(&self) -> Straight {
        Straight::lower(&self.program)
    }
}

/// What the action mapping does, with the action names (for the header).
fn action_text(kind: ActionKind, space: &ActionSpace) -> String {
    let names: Vec<String> = match space {
        ActionSpace::Discrete { names, n } => (0..*n as usize)
            .map(|i| format!("{i} {}", names.get(i).map_or("", String::as_str)))
            .collect(),
        ActionSpace::Box { low, high, names } => (0..low.len())
            .map(|i| {
                format!(
                    "{} in [{:?}, {:?}]",
                    names.get(i).cloned().unwrap_or_else(|| format!("a{i}")),
                    low[i],
                    high[i]
                )
            })
            .collect(),
    };
    match kind {
        ActionKind::Discrete2 => format!("1 when the output is > 0, else 0 (NaN gives 0): {}", names.join(", ")),
        ActionKind::DiscreteN => format!(
            "the index of the first largest output (NaN never wins; all NaN gives 0): {}",
            names.join(", ")
        ),
        ActionKind::Continuous => format!(
            "float32, each output rounded to float32 (NaN gives 0) and clipped to its bounds: {}",
            names.join(", ")
        ),
    }
}

/// Identifiers no observation name may take in any language: keywords, the names the generated code uses
/// itself, and the math library's.
const RESERVED: &[&str] = &[
    // Python
    "False",
    "None",
    "True",
    "and",
    "as",
    "assert",
    "async",
    "await",
    "break",
    "class",
    "continue",
    "def",
    "del",
    "elif",
    "else",
    "except",
    "finally",
    "for",
    "from",
    "global",
    "if",
    "import",
    "in",
    "is",
    "lambda",
    "nonlocal",
    "not",
    "or",
    "pass",
    "raise",
    "return",
    "try",
    "while",
    "with",
    "yield",
    "math",
    "array",
    "abs",
    "float",
    "int",
    "len",
    "list",
    "print",
    "range",
    // C
    "auto",
    "case",
    "char",
    "const",
    "default",
    "do",
    "double",
    "enum",
    "extern",
    "goto",
    "inline",
    "long",
    "register",
    "restrict",
    "short",
    "signed",
    "sizeof",
    "static",
    "struct",
    "switch",
    "typedef",
    "union",
    "unsigned",
    "void",
    "volatile",
    "exp",
    "log",
    "sin",
    "cos",
    "tanh",
    "fabs",
    "copysign",
    "isnan",
    "main",
    // Rust
    "crate",
    "dyn",
    "extern",
    "fn",
    "impl",
    "let",
    "loop",
    "match",
    "mod",
    "move",
    "mut",
    "pub",
    "ref",
    "self",
    "Self",
    "super",
    "trait",
    "type",
    "unsafe",
    "use",
    "where",
    "f32",
    "f64",
    "usize",
    "u32",
    "std",
    "core",
    // the generated code's own names
    "obs",
    "action",
    "best",
    "best_value",
    "outputs",
    "enumerate",
    "ValueError",
    "NAN",
    "INFINITY",
    "HUGE_VAL",
    "NULL",
    "value",
    "policy",
    "pdiv",
    "pexp",
    "plog",
    "psin",
    "pcos",
    "to_f32",
    "clip",
    "ACTION_LOW",
    "ACTION_HIGH",
    "F32_OVERFLOW",
];

/// One identifier per observation dimension, valid in Python, C and Rust alike: the observation's name with
/// anything but letters, digits and `_` made `_`; `in<i>` when that is empty, reserved, starts with a digit,
/// looks like a generated name or repeats an earlier one.
pub fn input_names(obs_names: &[String]) -> Vec<String> {
    let generated = |s: &str| {
        let digits = |rest: &str| !rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit());
        ["r", "in", "out"].iter().any(|p| s.strip_prefix(p).is_some_and(digits))
    };
    let mut taken = std::collections::HashSet::new();
    obs_names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let s: String = n
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' })
                .collect();
            let ok = !s.is_empty()
                && !s.starts_with(|c: char| c.is_ascii_digit())
                && !s.starts_with("__")
                && s != "_"
                && !RESERVED.contains(&s.as_str())
                && !generated(&s)
                && !taken.contains(&s);
            let name = if ok { s } else { format!("in{i}") };
            taken.insert(name.clone());
            name
        })
        .collect()
}

/// The shortest decimal that reads back as `x` in Python, C and Rust (`{:?}` is shortest round-trip and
/// always has a `.` or an exponent, so it is a floating literal in all three); `None` for NaN and the
/// infinities, which each language spells its own way.
pub fn finite_literal(x: f64) -> Option<String> {
    x.is_finite().then(|| format!("{x:?}"))
}

/// The code for `lang` (LaTeX: the formula).
pub fn export(x: &Exportable, lang: Lang) -> Result<String, ExportError> {
    Ok(match lang {
        Lang::Python => python::render(x),
        Lang::C => c::render(x),
        Lang::Rust => rust::render(x),
        Lang::Latex => {
            let body = x.latex.as_ref().ok_or(ExportError::NoGenome)?;
            let mut out = String::new();
            let header = x.header();
            for l in header.iter().take(1).chain(&x.about) {
                out.push_str(&format!("% {l}\n"));
            }
            for l in x.formula.lines() {
                out.push_str(&format!("% formula: {l}\n"));
            }
            out.push_str(
                "% Protected operators: a/b is a/b unless |b| <= 1e-4 (then 10000); exp(x) is e^x unless |x| >= 32\n",
            );
            out.push_str("% (then 100000); log(x) is ln|x| unless |x| <= 1e-5 (then 10000).\n");
            out.push_str(body);
            out.push('\n');
            out
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_names_keep_plain_names_and_replace_the_rest() {
        let names: Vec<String> = ["x", "theta dot", "cos", "in3", "x", "2d", "", "r0", "ok_1"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            input_names(&names),
            ["x", "theta_dot", "in2", "in3", "in4", "in5", "in6", "in7", "ok_1"]
        );
    }

    #[test]
    fn literals_read_back_exactly() {
        assert_eq!(finite_literal(0.1).unwrap(), "0.1");
        assert_eq!(finite_literal(-0.0).unwrap(), "-0.0");
        assert_eq!(finite_literal(1e-5).unwrap(), "1e-5");
        assert_eq!(finite_literal(10000.0).unwrap(), "10000.0");
        assert_eq!(finite_literal(f64::NAN), None);
        for x in [1.0 / 3.0, -18.04266615778468, 5e-324, f64::MAX] {
            assert_eq!(
                finite_literal(x).unwrap().parse::<f64>().unwrap().to_bits(),
                x.to_bits()
            );
        }
    }

    #[test]
    fn languages_parse_by_name_and_extension() {
        assert_eq!("python".parse::<Lang>().unwrap(), Lang::Python);
        assert_eq!("rs".parse::<Lang>().unwrap(), Lang::Rust);
        assert_eq!("C".parse::<Lang>().unwrap(), Lang::C);
        assert_eq!("tex".parse::<Lang>().unwrap(), Lang::Latex);
        assert!(
            "java"
                .parse::<Lang>()
                .unwrap_err()
                .to_string()
                .contains("python, c, rust and latex")
        );
    }
}
