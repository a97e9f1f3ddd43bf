//! What the page shows, as plain data: [`PageState`] is serialised to JSON and drawn by the page's script
//! (`assets/app.js`). A live run builds it from the engine's progress ([`PageState::generation`] and friends, on
//! the web thread); `gprl show DIR --http` builds it from the run directory's files ([`PageState::from_dir`]).

use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use crate::output::front::{FrontEntry, FrontFile};
use crate::output::policy::PolicyFile;
use crate::output::run_info::RunInfo;
use crate::output::{RunDir, read_json};
use crate::service::Snapshot;
use gprl_engine::checkpoint::{CHECKPOINT_FILE, Checkpoint};
use gprl_engine::genome::{Genome, GenomeVisitor, Shape};
use gprl_engine::history::HistoryRow;
use gprl_engine::population::Individual;
use gprl_engine::progress::{GenerationDetail, GenerationReport, RunStart};

/// The archive file a MAP-Elites run keeps in its run directory; shown as a heatmap when present.
pub(crate) const ARCHIVE_FILE: &str = "archive.json";

/// The status of a running run that has no worker to run its episodes on.
pub const WAITING: &str = "waiting for workers";

/// Events the page keeps (the newest).
const PAGE_EVENTS: usize = 200;

/// Everything the page draws.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub(crate) struct PageState {
    /// The environment id.
    pub env: String,
    /// Generations after the initial one.
    pub generations: u32,
    /// Episodes the whole training plans to simulate.
    pub planned_episodes: u64,
    /// The evaluator, e.g. `2 threads`.
    pub evaluator: String,
    /// `starting`, `running`, `testing`, `finished`, `stopped` or `failed`.
    pub status: String,
    /// The run is over: nothing more will change (the page stops listening).
    pub ended: bool,
    /// One point per completed generation.
    pub history: Vec<GenerationPoint>,
    /// The current Pareto front.
    pub front: Vec<FrontPoint>,
    /// The previous generation's front (drawn faint behind the current one).
    pub previous_front: Vec<FrontPoint>,
    /// The policy the run would return now (or returned).
    pub pick: Option<u64>,
    /// That policy's point and formula, whether or not it is on the front (the pick's evaluation floor can
    /// choose a policy the front dominates), and once the run is over its test.
    pub chosen: Option<Chosen>,
    /// The bandit's last generation.
    pub bandit: Option<Bandit>,
    /// The workers, for a distributed run.
    pub workers: Option<Workers>,
    /// `archive.json` of a MAP-Elites run, as the file holds it.
    pub archive: Option<Value>,
    /// The newest events of `events.jsonl`.
    pub events: Vec<Value>,
    /// The newest free-form messages of the run (e.g. "testing policy …").
    pub messages: Vec<String>,
}

/// One completed generation on the curves.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct GenerationPoint {
    /// The generation.
    pub generation: u32,
    /// Best mean return among the members.
    pub best_mean: f64,
    /// Mean of the members' mean returns.
    pub population_mean: Option<f64>,
    /// Size of the members' Pareto front.
    pub front_size: usize,
    /// Training episodes so far.
    pub episodes: u64,
    /// Episodes the whole training plans.
    pub planned_episodes: u64,
    /// Episodes per second in this generation.
    pub episodes_per_second: f64,
    /// Seconds left at this session's rate, when known.
    pub eta_seconds: Option<f64>,
    /// The bandit's budget of the generation.
    pub budget: Option<u32>,
}

/// One policy of a front.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct FrontPoint {
    /// Policy id.
    pub id: u64,
    /// Mean training return.
    pub mean: f64,
    /// The complexity objective.
    pub complexity: u32,
    /// The simplified formula.
    pub formula: String,
    /// Training episodes.
    pub evaluations: u64,
    /// The current pick.
    pub chosen: bool,
}

impl FrontPoint {
    /// The point of a front entry.
    fn of(e: &FrontEntry) -> FrontPoint {
        FrontPoint {
            id: e.id,
            mean: e.mean,
            complexity: e.complexity,
            formula: e.formula.clone(),
            evaluations: e.evaluations,
            chosen: e.chosen,
        }
    }
}

/// The policy the run would return now, or returned.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct Chosen {
    /// Its point, formula and training episodes.
    #[serde(flatten)]
    pub point: FrontPoint,
    /// Whether the front lists it (else it is drawn apart from the front's points).
    pub on_front: bool,
    /// Its test on fresh episodes, once the run is over.
    pub test: Option<TestScore>,
}

/// The chosen policy's test.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub(crate) struct TestScore {
    /// Mean return.
    pub mean: f64,
    /// Standard deviation of the returns.
    pub std: f64,
    /// Episodes.
    pub episodes: u64,
}

impl Chosen {
    /// The returned policy as `policy.json` records it, against the listed `front`.
    pub(crate) fn of_policy(p: &PolicyFile, front: &[FrontPoint]) -> Chosen {
        Chosen {
            point: FrontPoint {
                id: p.id,
                mean: p.train_mean,
                complexity: p.complexity,
                formula: p.formula.clone(),
                evaluations: p.train_evaluations,
                chosen: true,
            },
            on_front: front.iter().any(|f| f.id == p.id),
            test: Some(TestScore {
                mean: p.test_mean,
                std: p.test_std,
                episodes: p.test_episodes,
            }),
        }
    }
}

/// How the bandit spent one generation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct Bandit {
    /// The generation.
    pub generation: u32,
    /// Its budget (UCB rounds T).
    pub budget: u32,
    /// Episodes per policy, as `[id, episodes]`, most first.
    pub spread: Vec<[u64; 2]>,
}

/// The workers of a distributed run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub(crate) struct Workers {
    /// Remote workers connected.
    pub connected: usize,
    /// In-process worker threads.
    pub local: usize,
    /// Slots of all workers.
    pub slots: u64,
    /// Share of the slots holding a lease (0 to 1).
    pub busy: f64,
    /// Jobs waiting for a worker.
    pub queued: usize,
    /// Episodes accepted per second (last 5 s).
    pub episodes_per_second: f64,
    /// Remote sessions lost.
    pub lost: u64,
    /// Sessions quarantined.
    pub quarantined: u64,
    /// Leases re-queued.
    pub requeued: u64,
}

impl Workers {
    /// The page's view of a scheduler snapshot.
    pub(crate) fn of(s: &Snapshot) -> Workers {
        Workers {
            connected: s.remote_workers,
            local: s.local_workers,
            slots: s.slots,
            busy: if s.slots > 0 {
                (s.leases_outstanding as f64 / s.slots as f64).min(1.0)
            } else {
                0.0
            },
            queued: s.jobs_queued,
            episodes_per_second: s.episodes_per_second,
            lost: s.workers_lost,
            quarantined: s.workers_quarantined,
            requeued: s.book.requeued,
        }
    }
}

/// Why a run directory cannot be shown.
#[derive(Debug, thiserror::Error)]
pub(crate) enum PageError {
    /// Not a run directory.
    #[error("{0} is not a gprl run directory (no checkpoint.json)")]
    NotARun(String),
    /// A file could not be read.
    #[error(transparent)]
    Read(#[from] crate::output::OutputError),
    /// The checkpoint could not be read.
    #[error(transparent)]
    Checkpoint(#[from] crate::output::checkpoint::CheckpointFileError),
    /// `policy.json` does not match its own genome.
    #[error("{path}: the policy does not match itself: {error}")]
    Policy {
        /// The file.
        path: String,
        /// What differs.
        error: crate::output::policy::PolicyError,
    },
    /// `front.json` does not match the run's other files.
    #[error("{path}: the front does not match the run: {error}")]
    Front {
        /// The file.
        path: String,
        /// What differs (boxed: the error is large beside the others).
        error: Box<crate::output::front_check::FrontError>,
    },
}

impl PageState {
    /// A run (or a resumed session) starts.
    pub(crate) fn start(&mut self, s: &RunStart) {
        self.env = s.env.clone();
        self.generations = s.generations;
        self.planned_episodes = s.planned_episodes;
        self.evaluator = s.evaluator.clone();
        self.status = "running".into();
    }

    /// Whether the run has no slot to run its episodes on (no worker connected and no local slot): while it goes
    /// on, the status says it waits for workers instead of "running", and "running" again once one is there.
    pub fn waiting_for_workers(&mut self, waiting: bool) {
        match (self.status.as_str(), waiting) {
            ("running", true) => self.status = WAITING.into(),
            (WAITING, false) => self.status = "running".into(),
            _ => {}
        }
    }

    /// The detail of a generation arrives (before its report): the front moves on (its formulas are made here).
    pub(crate) fn detail(&mut self, d: &GenerationDetail) {
        let (front, off_front) = crate::output::report::live_front_of(&d.front, d.pick);
        self.detail_with(d, &front, &off_front);
    }

    /// [`PageState::detail`] with the front's entries made: `front`, and `off_front`, the pick's entry when the
    /// front does not list it.
    fn detail_with(&mut self, d: &GenerationDetail, front: &[FrontEntry], off_front: &[FrontEntry]) {
        self.previous_front = std::mem::take(&mut self.front);
        self.front = front.iter().map(FrontPoint::of).collect();
        self.pick = d.pick;
        self.chosen = d.pick.and_then(|id| match self.front.iter().find(|p| p.id == id) {
            Some(p) => Some(Chosen {
                point: p.clone(),
                on_front: true,
                test: None,
            }),
            None => off_front.iter().find(|e| e.id == id).map(|e| Chosen {
                point: FrontPoint::of(e),
                on_front: false,
                test: None,
            }),
        });
        let mut spread: Vec<[u64; 2]> = d.spread.iter().map(|&(id, n)| [id, n]).collect();
        spread.sort_by(|a, b| b[1].cmp(&a[1]).then(a[0].cmp(&b[0])));
        self.bandit = Some(Bandit {
            generation: d.generation,
            budget: d.budget,
            spread,
        });
    }

    /// A generation completed; `detail` is the one given for it, if any.
    pub(crate) fn generation(&mut self, r: &GenerationReport, detail: Option<&GenerationDetail>) {
        let eta = (r.episodes_per_second > 0.0)
            .then(|| r.planned_episodes.saturating_sub(r.episodes) as f64 / r.episodes_per_second);
        self.planned_episodes = r.planned_episodes;
        self.history.retain(|p| p.generation < r.generation);
        self.history.push(GenerationPoint {
            generation: r.generation,
            best_mean: r.best_mean,
            population_mean: detail.map(|d| d.population_mean),
            front_size: r.front_size,
            episodes: r.episodes,
            planned_episodes: r.planned_episodes,
            episodes_per_second: r.generation_episodes_per_second,
            eta_seconds: eta,
            budget: detail.map(|d| d.budget),
        });
    }

    /// Appends an event, keeping the newest [`PAGE_EVENTS`].
    pub(crate) fn event(&mut self, event: Value) {
        if self.events.len() == PAGE_EVENTS {
            self.events.remove(0);
        }
        self.events.push(event);
    }

    /// Appends a message, keeping the newest 20.
    pub(crate) fn message(&mut self, text: &str) {
        if self.messages.len() == 20 {
            self.messages.remove(0);
        }
        self.messages.push(text.to_string());
        if text.starts_with("testing policy") {
            self.status = "testing".into();
        }
    }

    /// Replaces the front with the one `front.json` lists and the pick with `policy.json`'s, when it could be
    /// read (the run's final word).
    pub(crate) fn final_front(&mut self, front: &FrontFile, policy: Option<&PolicyFile>) {
        if !self.front.is_empty() {
            self.previous_front = std::mem::take(&mut self.front);
        }
        self.front = front.front.iter().map(FrontPoint::of).collect();
        self.pick = front.front.iter().find(|e| e.chosen).map(|e| e.id);
        if let Some(p) = policy {
            self.pick = Some(p.id);
            self.chosen = Some(Chosen::of_policy(p, &self.front));
        }
    }

    /// Reads `archive.json` from `dir`, if there is one that parses.
    pub(crate) fn read_archive(&mut self, dir: &Path) {
        if let Ok(text) = std::fs::read_to_string(dir.join(ARCHIVE_FILE))
            && let Ok(value) = serde_json::from_str::<Value>(&text)
        {
            self.archive = Some(value);
        }
    }

    /// The history of earlier sessions, from the checkpoint of a resumed run.
    pub(crate) fn earlier_history(&mut self, rows: &[HistoryRow], planned_episodes: u64) {
        self.history = rows.iter().map(|r| point_of(r, planned_episodes)).collect();
    }

    /// The page of the run in `dir` from its files: `checkpoint.json` (configuration, history, and the front of
    /// an unfinished run), `front.json` and `run.json` of a finished one, `events.jsonl` and `archive.json`.
    pub(crate) fn from_dir(dir: &Path) -> Result<PageState, PageError> {
        let run_dir = RunDir::new(dir);
        if !run_dir.file(CHECKPOINT_FILE).exists() {
            return Err(PageError::NotARun(dir.display().to_string()));
        }
        let ck = crate::output::checkpoint::load(&run_dir)?;
        let e = &ck.config.evolution;
        let events = super::events::read(dir);
        // The plan the run itself printed and logged, which the search and the offspring tuning make (MAP-Elites
        // spends more per generation than the schedule's `fresh + T·k`); the schedule's sum only for a log
        // without a start.
        let planned = planned_from_events(&events).unwrap_or_else(|| {
            ck.config
                .schedule
                .total_episodes(e.generations, e.mu, e.lambda, ck.config.ucb.k)
                .saturating_add(ck.config.offspring_tuning.max_episodes_until(e.generations))
                .saturating_add(ck.config.teacher.max_episodes())
        });
        let mut page = PageState {
            env: ck.env.id.clone(),
            generations: e.generations,
            planned_episodes: planned,
            ended: true,
            ..PageState::default()
        };
        page.earlier_history(&ck.history, planned);
        let last = events
            .iter()
            .rev()
            .find_map(|v| v["event"].as_str().map(str::to_string));
        page.status = match last.as_deref() {
            Some("run_finished") => "finished",
            Some("run_failed") => "failed",
            _ if run_dir.file("front.json").exists() && run_dir.file("run.json").exists() => "finished",
            _ => "stopped",
        }
        .into();
        if page.status == "finished" {
            let front: FrontFile = read_json(&run_dir.file("front.json"))?;
            let policy = read_json::<PolicyFile>(&run_dir.file("policy.json")).ok();
            // What the page shows of a finished run is checked as `gprl show` checks it.
            if let Some(policy) = &policy {
                let path = |name: &str| run_dir.file(name).display().to_string();
                policy.verify().map_err(|error| PageError::Policy {
                    path: path("policy.json"),
                    error,
                })?;
                crate::output::front_check::check(&front, policy, Some(&ck)).map_err(|error| PageError::Front {
                    path: path("front.json"),
                    error: Box::new(error),
                })?;
            }
            page.final_front(&front, policy.as_ref());
            if let Ok(run) = read_json::<RunInfo>(&run_dir.file("run.json")) {
                page.evaluator = run.evaluator;
            }
        } else {
            /// The checkpoint's front once the genome is known.
            struct Front<'a>(&'a Checkpoint);
            impl GenomeVisitor for Front<'_> {
                type Output = Vec<FrontEntry>;
                fn visit<G: Genome>(self) -> Self::Output {
                    checkpoint_front::<G>(self.0)
                }
            }
            let front = ck.genome.visit(Front(&ck));
            page.front = front.iter().map(FrontPoint::of).collect();
        }
        if let Some(last) = ck.history.last() {
            page.bandit = Some(Bandit {
                generation: last.generation,
                budget: last.budget,
                spread: Vec::new(),
            });
        }
        page.workers = workers_from_events(&events);
        let skip = events.len().saturating_sub(PAGE_EVENTS);
        page.events = events.into_iter().skip(skip).collect();
        page.read_archive(dir);
        Ok(page)
    }
}

/// The planned episodes of the last session's `run_started` event (a session of a run taken further with
/// `--resume --generations` logs the new plan).
fn planned_from_events(events: &[Value]) -> Option<u64> {
    events
        .iter()
        .rev()
        .find(|v| v["event"] == "run_started")
        .and_then(|v| v["planned_episodes"].as_u64())
}

/// The curve point of a history row (a generation of an earlier session or a finished run).
fn point_of(r: &HistoryRow, planned_episodes: u64) -> GenerationPoint {
    GenerationPoint {
        generation: r.generation,
        best_mean: r.best_mean,
        population_mean: Some(r.population_mean),
        front_size: r.front_size,
        episodes: r.total_episodes,
        planned_episodes,
        episodes_per_second: if r.wall_seconds > 0.0 {
            r.episodes as f64 / r.wall_seconds
        } else {
            0.0
        },
        eta_seconds: None,
        budget: Some(r.budget),
    }
}

/// The front of a checkpoint's members (an unfinished run has no `front.json`); members that cannot be restored
/// are left out.
fn checkpoint_front<G: Genome>(ck: &Checkpoint) -> Vec<FrontEntry> {
    let shape = Shape::of(&ck.env);
    let members: Vec<Individual<G>> = ck
        .population
        .iter()
        .filter_map(|saved| Individual::<G>::restore(saved.clone(), &shape).ok())
        .collect();
    crate::output::report::live_front(&ck.env, &members, None)
}

/// What `events.jsonl` says of the workers of a finished run: sessions seen, lost and quarantined.
fn workers_from_events(events: &[Value]) -> Option<Workers> {
    let count = |name: &str| events.iter().filter(|v| v["event"] == name).count() as u64;
    let joined = count("worker_joined");
    if joined == 0 {
        return None;
    }
    let slots = events
        .iter()
        .filter(|v| v["event"] == "worker_joined")
        .filter_map(|v| v["slots"].as_u64())
        .sum();
    let requeued = events
        .iter()
        .filter(|v| v["event"] == "worker_left")
        .filter_map(|v| v["requeued"].as_u64())
        .sum();
    Some(Workers {
        connected: joined as usize,
        slots,
        lost: count("worker_left"),
        quarantined: count("worker_quarantined"),
        requeued,
        ..Workers::default()
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use gprl_engine::progress::FrontMembers;

    #[test]
    fn a_running_run_without_slots_waits_for_workers_and_runs_again_when_one_comes() {
        let mut page = PageState {
            status: "starting".into(),
            ..PageState::default()
        };
        // Before the run starts it is starting, whatever the slots.
        page.waiting_for_workers(true);
        assert_eq!(page.status, "starting");
        page.status = "running".into();
        page.waiting_for_workers(false);
        assert_eq!(page.status, "running");
        page.waiting_for_workers(true);
        assert_eq!(page.status, WAITING);
        page.waiting_for_workers(false);
        assert_eq!(page.status, "running");
        // The final test and the end are said as they are.
        for status in ["testing", "finished", "stopped", "failed"] {
            page.status = status.into();
            page.waiting_for_workers(true);
            assert_eq!(page.status, status);
        }
    }

    fn entry(id: u64, mean: f64, complexity: u32, chosen: bool) -> FrontEntry {
        FrontEntry {
            validation_mean: None,
            validation_std: None,
            tuned_from: None,
            id,
            mean,
            std: 1.0,
            evaluations: 10,
            complexity,
            simplified_complexity: complexity,
            features: Vec::new(),
            formula: format!("action = p{id} > 0"),
            bytecode: String::new(),
            chosen,
            duplicates: 0,
            duplicate_ids: Vec::new(),
        }
    }

    /// Gives `page` generation 4's detail with `pick`, whose front lists `front` and the pick's entry in `off`.
    fn detail(page: &mut PageState, pick: Option<u64>, front: Vec<FrontEntry>, off: Vec<FrontEntry>) {
        let d = GenerationDetail {
            generation: 4,
            budget: 2,
            spread: Vec::new(),
            population_mean: 0.0,
            pick,
            front: Arc::new(FrontMembers {
                genome: gprl_engine::genome::GenomeKind::Tree,
                env: gprl_core::envs::make("CartPole-v1").unwrap().spec().clone(),
                members: Vec::new(),
                off_front: Vec::new(),
            }),
        };
        page.detail_with(&d, &front, &off);
    }

    #[test]
    fn the_pick_is_on_the_page_whether_or_not_the_front_lists_it() {
        let mut page = PageState::default();
        detail(
            &mut page,
            Some(2),
            vec![entry(1, 5.0, 3, false), entry(2, 9.0, 5, true)],
            Vec::new(),
        );
        let chosen = page.chosen.clone().expect("a pick on the front");
        assert!(chosen.on_front);
        assert_eq!((chosen.point.id, chosen.point.complexity), (2, 5));

        // Dominated by the front (more complex, worse): the page still has its point and formula.
        detail(
            &mut page,
            Some(7),
            vec![entry(1, 5.0, 3, false)],
            vec![entry(7, 4.0, 9, true)],
        );
        let chosen = page.chosen.clone().expect("a pick off the front");
        assert!(!chosen.on_front);
        assert_eq!(
            (chosen.point.id, chosen.point.mean, chosen.point.complexity),
            (7, 4.0, 9)
        );
        assert_eq!(chosen.point.formula, "action = p7 > 0");
        let json = serde_json::to_value(&page).unwrap();
        assert_eq!(json["chosen"]["id"], 7);
        assert_eq!(json["chosen"]["on_front"], false);

        detail(&mut page, None, vec![entry(1, 5.0, 3, false)], Vec::new());
        assert_eq!(page.chosen, None);
    }
}
