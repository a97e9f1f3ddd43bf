//! What a run reports while it goes: the events ([`Progress`]) and their data. The engine only calls a
//! `Progress`; how the events are shown (a terminal's bar or lines, the live page, TensorBoard) is the caller's.

use gprl_core::envs::EnvSpec;

use crate::genome::GenomeKind;
use crate::population::SavedIndividual;

/// Facts known when a run (or a resumed session) starts.
#[derive(Clone, Debug, PartialEq)]
pub struct RunStart {
    /// The environment id.
    pub env: String,
    /// Generations after the initial one.
    pub generations: u32,
    /// The first generation this session runs.
    pub first_generation: u32,
    /// Episodes the whole training plans to simulate.
    pub planned_episodes: u64,
    /// Episodes already simulated (non-zero when resuming).
    pub done_episodes: u64,
    /// The evaluator, e.g. `2 threads`.
    pub evaluator: String,
}

/// What a finished generation reports.
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationReport {
    /// The generation just completed.
    pub generation: u32,
    /// Generations after the initial one.
    pub generations: u32,
    /// Training episodes so far.
    pub episodes: u64,
    /// Episodes the whole training plans to simulate.
    pub planned_episodes: u64,
    /// Training episodes per second in this session.
    pub episodes_per_second: f64,
    /// Environment steps per second in this session.
    pub steps_per_second: f64,
    /// Best mean return among the survivors.
    pub best_mean: f64,
    /// Complexity of that policy.
    pub best_complexity: u32,
    /// Size of the survivors' Pareto front.
    pub front_size: usize,
    /// Training episodes per second in this generation alone.
    pub generation_episodes_per_second: f64,
    /// The evaluator's live figures ([`crate::eval::Evaluator::live_status`]), e.g. connected workers.
    pub evaluator_status: Option<String>,
    /// Mean of the survivors' mean returns.
    pub population_mean: f64,
    /// Complexity of the policy the run's `pick` rule would choose from the survivors now (the same rule that
    /// chooses the returned policy after the last generation, on training means; no test episodes).
    pub pick_complexity: u32,
    /// The busy share of the evaluator's slots during this generation, in [0, 1], when the evaluator knows it
    /// ([`crate::eval::Evaluator::occupancy`]).
    pub utilisation: Option<f64>,
}

/// The members of a generation's first front as files hold them ([`SavedIndividual`], by increasing id), with
/// the environment they were evolved in: the receiver rebuilds them (`genome::dispatch`) and makes its entries
/// (simplification, formulas) on its own thread, so the formulas never delay a generation.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontMembers {
    /// Which representation the members' genomes are.
    pub genome: GenomeKind,
    /// The environment.
    pub env: EnvSpec,
    /// The members.
    pub members: Vec<SavedIndividual>,
    /// The pick when the front does not hold it (the pick's evaluation floor can choose a member that members
    /// with fewer episodes dominate); empty when it does, or there is no pick.
    pub off_front: Vec<SavedIndividual>,
}

/// What a finished generation shows beyond its [`GenerationReport`], for the live page ([`crate::web`]): only
/// built when a [`Progress`] asks for it ([`Progress::wants_detail`]).
#[derive(Clone, Debug)]
pub struct GenerationDetail {
    /// The generation just completed.
    pub generation: u32,
    /// The bandit's budget of this generation (UCB rounds T).
    pub budget: u32,
    /// Episodes each evaluated policy got in this generation, as (policy id, episodes), in pool order.
    pub spread: Vec<(u64, u64)>,
    /// Mean of the members' mean returns.
    pub population_mean: f64,
    /// The policy the run would return now ([`crate::finish::pick`] over the members), if one can be picked.
    pub pick: Option<u64>,
    /// The members of the generation's first front (the receiver lists each distinct policy once).
    pub front: std::sync::Arc<FrontMembers>,
}

/// A callback run on the file writer's thread once a checkpoint is on disk.
pub type Written = Box<dyn FnOnce() + Send>;

/// Receives the engine's progress events. A progress that wraps another (the stop-after and TensorBoard wrappers)
/// must forward every method, the defaulted ones included, or the wrapped one never sees them.
pub trait Progress {
    /// The run (or session) starts.
    fn start(&mut self, start: &RunStart);
    /// A generation completed (and was checkpointed).
    fn generation(&mut self, report: &GenerationReport);
    /// A free-form status line (e.g. "testing the chosen policy").
    fn message(&mut self, text: &str);
    /// Something the user should know and may act on (e.g. idle slots), said once; the default says it as a
    /// [`Progress::message`]. Terminal reporters print it on stderr.
    fn warning(&mut self, text: &str) {
        self.message(text);
    }
    /// The run ended (finished or stopped).
    fn finish(&mut self);
    /// Whether [`Progress::detail`] should be called (default: no, and the engine builds none).
    fn wants_detail(&self) -> bool {
        false
    }
    /// A completed generation's detail, just before its [`Progress::generation`] (only if wanted).
    fn detail(&mut self, _detail: &GenerationDetail) {}
    /// A callback to run once the checkpoint of `generation` is on disk (a checkpoint replaced by a newer one
    /// before it was written never runs its callback). Default: none.
    fn checkpoint_written(&mut self, _generation: u32) -> Option<Written> {
        None
    }
}

/// Reports nothing.
#[derive(Debug, Default)]
pub struct Silent;

impl Progress for Silent {
    fn start(&mut self, _: &RunStart) {}
    fn generation(&mut self, _: &GenerationReport) {}
    fn message(&mut self, _: &str) {}
    fn finish(&mut self) {}
}
