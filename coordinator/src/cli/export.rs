//! `gprl export`: a policy as standalone code or LaTeX, and `--check`, which runs that code and compares its
//! actions with the VM's.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::console::{outln, outp};
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;

/// `gprl export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The policy file written by `gprl train`, or its run directory.
    pub policy: PathBuf,
    /// The language: python, c, rust or latex (with `--check`: only this one; default all code languages).
    #[arg(long)]
    pub lang: Option<String>,
    /// The formula as LaTeX (the same as `--lang latex`).
    #[arg(long, conflicts_with = "lang")]
    pub latex: bool,
    /// Write to this file instead of standard output (with `--check`: write it, then check it).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Run the exported code with the installed toolchains and compare every action with the VM's.
    #[arg(long)]
    pub check: bool,
    /// With `--check`: check this file (in the language of `--lang` or its extension) instead of a fresh export.
    #[arg(long, requires = "check", conflicts_with = "output")]
    pub code: Option<PathBuf>,
    /// With `--check`: observations taken from episodes (more are added: scaled and special values).
    #[arg(long, default_value_t = crate::export::check::DEFAULT_OBSERVATIONS)]
    pub observations: usize,
}

/// `gprl export`: the code (or LaTeX) on standard output or in `-o FILE`; with `--check`, the report of each
/// language and failure unless every language checked gave identical actions.
pub(super) fn run(a: ExportArgs) -> Result<ExitCode> {
    use crate::export::{self, Lang, check};
    let lang: Option<Lang> = if a.latex {
        Some(Lang::Latex)
    } else {
        a.lang.as_deref().map(str::parse).transpose()?
    };
    let x = export::load(&a.policy).with_context(|| format!("{}", a.policy.display()))?;
    if !a.check {
        // `-o policy.rs` says the language by its extension.
        let by_extension = a
            .output
            .as_deref()
            .and_then(|p| p.extension())
            .and_then(|e| e.to_str())
            .and_then(|e| e.parse::<Lang>().ok());
        let lang = lang.or(by_extension).ok_or_else(|| {
            anyhow!("--lang is required: python, c, rust or latex (or -o FILE.py/.c/.rs/.tex, or --check)")
        })?;
        let text = export::export(&x, lang)?;
        match &a.output {
            Some(path) => std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?,
            None => outp!("{text}"),
        }
        return Ok(ExitCode::SUCCESS);
    }
    if lang == Some(Lang::Latex) {
        bail!("--check runs code: LaTeX is a formula (check python, c or rust)");
    }
    if a.observations == 0 {
        bail!("--observations must be at least 1");
    }
    // The file to check, when it is not a fresh export: --code, or -o once written.
    let given: Option<(PathBuf, Lang)> = match (&a.code, &a.output) {
        (Some(path), _) | (None, Some(path)) => {
            let by_extension = path
                .extension()
                .and_then(|e| e.to_str())
                .and_then(|e| e.parse::<Lang>().ok());
            let l = lang.or(by_extension).ok_or_else(|| {
                anyhow!(
                    "{}: say which language it is with --lang (python, c or rust)",
                    path.display()
                )
            })?;
            if l == Lang::Latex {
                bail!("{}: --check runs code, not LaTeX", path.display());
            }
            if a.code.is_none() {
                std::fs::write(path, export::export(&x, l)?)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            Some((path.clone(), l))
        }
        (None, None) => None,
    };
    let langs: Vec<Lang> = match (&given, lang) {
        (Some((_, l)), _) => vec![*l],
        (None, Some(l)) => vec![l],
        (None, None) => export::CODE_LANGS.to_vec(),
    };
    let obs = check::observations(&x, a.observations);
    outln!("{}: {} observations ({})", x.env.id, obs.rows.len(), obs.source);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let work = std::env::temp_dir().join(format!("gprl-export-check-{}-{nanos}", std::process::id()));
    let (mut checked, mut failed) = (0, 0);
    for l in langs {
        let code = match &given {
            Some((path, _)) => {
                std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?
            }
            None => export::export(&x, l)?,
        };
        let outcome = check::check(&x, l, &code, &obs, &work.join(l.name()));
        outln!("{l} ({}): {outcome}", check::tool(l));
        match outcome {
            check::Outcome::Skipped(_) => {}
            o if o.passed() => checked += 1,
            _ => failed += 1,
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    if failed > 0 {
        bail!("{failed} language(s) did not compute the VM's actions");
    }
    if checked == 0 {
        bail!("no toolchain found (python3, cc, rustc): nothing was checked");
    }
    Ok(ExitCode::SUCCESS)
}
