//! `gprl show`: a run's front and chosen policy on the terminal, or its page with `--http`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, anyhow};
use clap::Args;

use super::evaluator::parse_addr;
use super::{invalid_note, page_token, verified_policy};
use crate::console::{errln, outln};
use crate::output::RunDir;
use crate::output::front::FrontFile;
use crate::output::front_check;
use crate::output::run_info::RunInfo;
use gprl_engine::checkpoint::CHECKPOINT_FILE;

/// `gprl show`.
#[derive(Debug, Args)]
pub struct ShowArgs {
    /// A run directory.
    pub dir: PathBuf,
    /// Serve the run's page at http://HOST:PORT/ until Ctrl-C instead of printing (finished or interrupted runs).
    #[arg(long, value_name = "HOST:PORT")]
    pub http: Option<String>,
}

/// Why `dir` has no results to show: not a directory, not a run, or a run that has not finished.
fn not_shown(dir: &RunDir) -> anyhow::Error {
    let shown = dir.path.display();
    if !dir.path.is_dir() {
        return anyhow!("{shown}: no such directory");
    }
    if dir.file(CHECKPOINT_FILE).exists() {
        return match crate::output::checkpoint::load(dir) {
            Ok(ck) => anyhow!(
                "run not finished (generation {} of {}); resume with `gprl train --resume {shown}`",
                ck.generation,
                ck.config.evolution.generations
            ),
            Err(e) => anyhow!("run not finished, and {e}"),
        };
    }
    if dir.file("config.toml").exists() {
        return anyhow!(
            "run not finished (stopped before the initial population was evaluated, so nothing to resume); start it \
             again with `gprl train --config {} --out {shown}`",
            dir.file("config.toml").display()
        );
    }
    anyhow!("{shown} is not a gprl run directory (no config.toml / checkpoint.json)")
}

/// `gprl show`.
pub(super) fn run(a: ShowArgs) -> Result<ExitCode> {
    let dir = RunDir::new(&a.dir);
    if let Some(http) = &a.http {
        let addr = parse_addr("--http", http)?;
        let token = page_token(&addr, None, &dir.path)?;
        let token_file = token.as_ref().map(|(_, path)| path.clone());
        crate::web::show(&dir.path, addr, token.map(|(t, _)| t), |bound| {
            // Said once the page listens: `--http 0.0.0.0:0` has its port only then.
            if let Some(path) = &token_file {
                errln!(
                    "--http {bound} is reachable from other machines: the page needs the run's token, in {}; open \
                     http://HOST:{}/?token=TOKEN once (a cookie keeps it)",
                    path.display(),
                    bound.port()
                );
            }
            errln!("page on http://{bound}/ (Ctrl-C to stop)");
        })?;
        return Ok(ExitCode::SUCCESS);
    }
    if !(dir.file("front.json").exists() && dir.file("policy.json").exists()) {
        return Err(not_shown(&dir));
    }
    let front: FrontFile = dir.read_json("front.json")?;
    let (policy, _) = verified_policy(&dir.file("policy.json"))?;
    let checkpoint = crate::output::checkpoint::load(&dir).ok();
    // The front is printed as trusted as the policy: each entry derived again from the run's files.
    let checked = front_check::check(&front, &policy, checkpoint.as_ref())
        .with_context(|| format!("{}: the front does not match the run", dir.file("front.json").display()))?;
    // A finished run taken further (`--resume --generations`) keeps its earlier end's files until it ends again.
    if let Some(ck) = &checkpoint
        && ck.config.evolution.generations != front.generations
    {
        outln!(
            "note: the run now goes to {} generations (at generation {}; resume with `gprl train --resume {}`); \
             below is its earlier end after {}",
            ck.config.evolution.generations,
            ck.generation,
            dir.path.display(),
            front.generations
        );
    }
    outln!(
        "{} seed {} after {} generations",
        front.env,
        front.seed,
        front.generations
    );
    outln!(
        "{:>10} {:>12} {:>10} {:>6} {:>10} {:>5}  formula",
        "id",
        "mean",
        "std",
        "evals",
        "complexity",
        "dups"
    );
    for e in &front.front {
        let formula = e.formula.replace('\n', "; ");
        let mark = if e.chosen { "*" } else { " " };
        outln!(
            "{mark}{:>9} {:>12.2} {:>10.2} {:>6} {:>10} {:>5}  {formula}",
            e.id,
            e.mean,
            e.std,
            e.evaluations,
            e.complexity,
            e.duplicates
        );
    }
    let off_front = crate::output::report::chosen_off_front(policy.id, &front);
    if off_front {
        // The star still marks a row: the chosen policy's own, below the front it is not on.
        outln!(
            "*{:>9} {:>12.2} {:>10.2} {:>6} {:>10} {:>5}  {}  (not on the front)",
            policy.id,
            policy.train_mean,
            policy.train_std,
            policy.train_evaluations,
            policy.complexity,
            "-",
            policy.formula.replace('\n', "; ")
        );
    }
    if !checked.unchecked.is_empty() {
        let ids: Vec<String> = checked.unchecked.iter().map(|id| format!("#{id}")).collect();
        let noun = if ids.len() == 1 { "entry" } else { "entries" };
        outln!(
            "note: front.json's {noun} {} could not be checked ({})",
            ids.join(", "),
            checked.why
        );
    }
    if front.front.iter().any(|e| e.duplicates > 0) {
        outln!("(dups: other front members with the same simplified bytecode, so the same policy, listed once)");
    }
    if off_front {
        let floor = checkpoint.as_ref().map(|ck| ck.config.pick.min_evaluations);
        outln!("note: {}", crate::output::report::off_front_note(floor));
    }
    outln!();
    outln!(
        "chosen (*): #{} complexity {}, features: {}",
        policy.id,
        policy.complexity,
        policy.features.join(", ")
    );
    for line in policy.formula.lines() {
        outln!("    {line}");
    }
    super::train::print_readable(&policy.formula, &policy.bytecode, &policy.env);
    outln!(
        "test: {:.2} ± {:.2} over {} episodes{}",
        policy.test_mean,
        policy.test_std,
        policy.test_episodes,
        invalid_note(policy.test_invalid_episodes)
    );
    if let Ok(run) = dir.read_json::<RunInfo>("run.json") {
        outln!(
            "run: {} episodes, {} steps, {:.1} s ({})",
            run.episodes,
            run.steps,
            run.wall_seconds,
            run.evaluator
        );
    }
    Ok(ExitCode::SUCCESS)
}
