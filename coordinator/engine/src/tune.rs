//! Constant tuning: evolution finds a policy's structure, and its constants are whatever mutation happened to
//! leave; after the last generation the constants of the best front members are optimised on episode returns
//! by a (1+1) evolution strategy with the 1/5th success rule (Rechenberg; Kern et al., Learning probability
//! distributions in continuous evolutionary algorithms, Natural Computing 2004), and the tuned policy goes back
//! on the front beside its original, with the same structure and so the same complexity.
//!
//! The strategy, per tuned member with constants `x` (tree GP: the constant leaves; linear GP: the constant
//! registers effective code reads; [`crate::genome::Genome::constants`]):
//!
//! - a child `y_i = x_i + σ · d_i · N(0, 1)`, with the per-constant scale `d_i = max(|x⁰_i|, 0.1)` fixed from the
//!   starting values (a constant of 5 moves by about 5σ, one of 0.02 by 0.1σ) and σ starting at `sigma`;
//! - parent and child play the same `episodes` episodes, seeds [`seeds::tuning_seed`]`(run, slot, t, e)` of
//!   comparison `t` (common random numbers: the comparison sees what the constants do, not which initial
//!   states were drawn), fresh for every comparison, so a parent that was lucky once is re-measured and loses
//!   its luck;
//! - the child replaces the parent when its mean is strictly higher (a success), and σ ← σ · e^(1/3) on a
//!   success, σ ← σ · e^(−1/12) on a failure: σ is stationary at a success rate of 1/5.
//!
//! With `strategy = "cmaes"` ([`Strategy::Cmaes`]) the search is instead the teacher's CMA-ES
//! ([`crate::cmaes::Cmaes`]) over `x_i / d_i` from σ = `sigma`: per iteration `population` candidates play the
//! same fresh episodes and are ranked on them, so the steps that paid move all constants together and the
//! covariance learns which constants trade off; at the end its mean plays fresh episodes once more, an unbiased
//! estimate (the (1+1) strategy tries one random direction a comparison). An iteration in which no candidate
//! of any member compiles ends the tuning there.
//!
//! The strategy is a pure function of its start, its RNG and the objective ([`OnePlusOne`], [`maximise`]); the
//! run's episodes go through the engine's evaluator ([`tune`]), one batch per comparison holding every tuned
//! member's parent and child (CMA-ES: one per iteration holding every member's candidates, and one for the
//! final means), so the result is the same for any number of workers. The RNG is the portable
//! [`gprl_core::rng`] stream of [`seeds::tuning_rng`], so a tuning is the same on every machine (the `cmaes`
//! crate draws from `rand`'s generators, whose streams `rand` does not promise to keep across versions and
//! platforms, which is why it is not used here).

use std::sync::Arc;

use gprl_core::rng::{PortableRng, normal};
use serde::{Deserialize, Serialize};

use crate::cmaes::Cmaes;
use crate::eval::Spend;
use crate::eval::ucb::ReturnStats;
use crate::eval::{EpisodeJob, EpisodeResult, PolicyCode};
use crate::genome::{Genome, Shape};
use crate::invalid::Invalid;
use crate::population::Individual;
use crate::seeds;

/// Most members, comparisons or episodes per comparison the section may ask for (each): far past what helps,
/// small enough that a typo cannot queue billions of jobs.
pub(crate) const MAX_TUNING: u64 = 100_000;

/// The smallest per-constant step scale, so a constant that is 0 (or nearly) still moves.
pub(crate) const MIN_SCALE: f64 = 0.1;

/// σ's factor after a success (e^(1/3)); after a failure it is this to the power −1/4, so σ is stationary
/// at a success rate of 1/5.
pub(crate) fn success_factor() -> f64 {
    (1.0f64 / 3.0).exp()
}

/// The members a `[tuning]` section that does not name `members` tunes.
pub(crate) const DEFAULT_TUNING_MEMBERS: usize = 3;

/// [`DEFAULT_TUNING_MEMBERS`], for serde.
fn default_members() -> usize {
    DEFAULT_TUNING_MEMBERS
}

/// The `[tuning]` section. Absent, tuning is off; present, it tunes [`DEFAULT_TUNING_MEMBERS`] members unless
/// `members` says otherwise, and each key it leaves out has its [`Default`] value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TuningConfig {
    /// Front members whose constants are tuned (0: off), chosen in the pick's order (see [`crate::finish`]).
    #[serde(default = "default_members")]
    pub members: usize,
    /// Comparisons (parent against child) per tuned member; with CMA-ES, its iterations (generations).
    pub iterations: u32,
    /// Episodes each candidate plays per comparison (the same seeds for both; with CMA-ES, for all of an
    /// iteration's candidates).
    pub episodes: u32,
    /// The starting step size σ, relative to each constant's scale.
    pub sigma: f64,
    /// The search: [`Strategy::OnePlusOne`] (the default, left out of the file) or [`Strategy::Cmaes`].
    #[serde(skip_serializing_if = "Strategy::is_default")]
    pub strategy: Strategy,
    /// CMA-ES's candidates per iteration (λ), each playing `episodes` episodes on the iteration's seeds; only with
    /// `strategy = "cmaes"` (left out of the file at its default).
    #[serde(skip_serializing_if = "is_default_population")]
    pub population: usize,
}

/// How [`tune`] searches a member's constants.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// The (1+1) evolution strategy of the module doc: per iteration a parent and a child on common episodes.
    #[default]
    OnePlusOne,
    /// CMA-ES ([`crate::cmaes::Cmaes`]) over the constants in units of their scales: per iteration `population`
    /// candidates on common episodes, and at the end the strategy's mean, measured on fresh common episodes.
    Cmaes,
}

impl Strategy {
    /// Whether this is the default strategy (then the configuration file leaves the key out).
    fn is_default(&self) -> bool {
        *self == Strategy::default()
    }
}

/// CMA-ES's candidates per iteration a `[tuning]` section that does not name `population` gets.
pub const DEFAULT_TUNING_POPULATION: usize = 8;

/// Whether `p` is [`DEFAULT_TUNING_POPULATION`] (then the configuration file leaves the key out).
fn is_default_population(p: &usize) -> bool {
    *p == DEFAULT_TUNING_POPULATION
}

impl Default for TuningConfig {
    /// Off; the other keys hold the values a section that only sets `members` gets.
    fn default() -> TuningConfig {
        TuningConfig {
            members: 0,
            iterations: 40,
            episodes: 32,
            sigma: 0.1,
            strategy: Strategy::OnePlusOne,
            population: DEFAULT_TUNING_POPULATION,
        }
    }
}

/// The `[offspring_tuning]` section: during evolution, every `every` generations, the constants of the
/// generation's `members` best policies (by training mean after the bandit, among those with constants) are tuned
/// as the module doc says, for `iterations` comparisons of `episodes` episodes, and each tuned policy joins the
/// generation's pool as a new policy (its structure, so its complexity, unchanged; its mean from its last
/// comparison) for selection to keep or drop: Lamarckian constant tuning. The episodes count in the generation's.
/// Absent (or `members = 0`), off; present, it tunes [`DEFAULT_TUNING_MEMBERS`] policies unless `members` says
/// otherwise, and each key it leaves out has its [`Default`] value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OffspringTuningConfig {
    /// Policies tuned per tuning generation (0: off; a section that does not name it, [`DEFAULT_TUNING_MEMBERS`]).
    #[serde(default = "default_members")]
    pub members: usize,
    /// Tune in generations 1, 1 + every, 1 + 2·every, … (generation 0 is the random initial population).
    pub every: u32,
    /// Comparisons (parent against child) per tuned policy.
    pub iterations: u32,
    /// Episodes each candidate plays per comparison (the same seeds for both).
    pub episodes: u32,
    /// The starting step size σ, relative to each constant's scale.
    pub sigma: f64,
}

impl Default for OffspringTuningConfig {
    /// Off; the other keys hold the values a section that only sets `members` gets.
    fn default() -> OffspringTuningConfig {
        OffspringTuningConfig {
            members: 0,
            every: 1,
            iterations: 4,
            episodes: 8,
            sigma: 0.1,
        }
    }
}

impl OffspringTuningConfig {
    /// Whether offspring tuning is off (then the configuration file leaves the section out).
    pub(crate) fn is_off(&self) -> bool {
        self.members == 0
    }

    /// Whether generation `g` tunes.
    pub(crate) fn tunes_in(&self, g: u32) -> bool {
        !self.is_off() && g >= 1 && (g - 1).is_multiple_of(self.every)
    }

    /// The strategy's settings for one tuning generation, as the final tuning's section.
    pub(crate) fn as_tuning(&self) -> TuningConfig {
        TuningConfig {
            members: self.members,
            iterations: self.iterations,
            episodes: self.episodes,
            sigma: self.sigma,
            strategy: Strategy::OnePlusOne,
            population: DEFAULT_TUNING_POPULATION,
        }
    }

    /// The most episodes one tuning generation can spend.
    pub(crate) fn max_episodes(&self) -> u64 {
        self.as_tuning().max_episodes()
    }

    /// The most episodes it can spend in generations `1..=generations`: its most per tuning generation.
    pub fn max_episodes_until(&self, generations: u32) -> u64 {
        let tuning_generations = (1..=generations).filter(|&g| self.tunes_in(g)).count() as u64;
        tuning_generations.saturating_mul(self.max_episodes())
    }

    /// Checks the section; the error names the key, its value and what is allowed.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        bound("offspring_tuning.members", self.members as u64, 0)?;
        if self.is_off() {
            return Ok(());
        }
        bound("offspring_tuning.every", u64::from(self.every), 1)?;
        check_strategy(
            [
                "offspring_tuning.iterations",
                "offspring_tuning.episodes",
                "offspring_tuning.sigma",
            ],
            &self.as_tuning(),
        )
    }
}

/// `v` is at least `low` and at most [`MAX_TUNING`], or the error naming `key`.
pub(crate) fn bound(key: &'static str, v: u64, low: u64) -> Result<(), Invalid> {
    if v < low || v > MAX_TUNING {
        Err(Invalid::new(
            key,
            &v,
            format!("must be at least {low} and at most {MAX_TUNING}"),
        ))
    } else {
        Ok(())
    }
}

/// Checks the strategy's iterations, episodes and σ of `t`, named in errors by `keys` (the section's own).
fn check_strategy(keys: [&'static str; 3], t: &TuningConfig) -> Result<(), Invalid> {
    bound(keys[0], u64::from(t.iterations), 1)?;
    bound(keys[1], u64::from(t.episodes), 1)?;
    if !(t.sigma.is_finite() && t.sigma > 0.0 && t.sigma <= 100.0) {
        return Err(Invalid::new(keys[2], &t.sigma, "must be a number in (0, 100]"));
    }
    Ok(())
}

/// Which of `pool` an offspring tuning tunes (indices, in tuning order): the `members` valid policies with
/// constants (`has_constants`) of highest training mean, ties to the lower id.
pub fn offspring_targets<G>(pool: &[Individual<G>], members: usize, has_constants: impl Fn(&G) -> bool) -> Vec<usize> {
    let mut best: Vec<usize> = (0..pool.len())
        .filter(|&i| pool[i].stats.is_valid() && has_constants(&pool[i].genome))
        .collect();
    best.sort_by(|&a, &b| {
        let (a, b) = (&pool[a], &pool[b]);
        b.stats.mean.total_cmp(&a.stats.mean).then(a.id.cmp(&b.id))
    });
    best.truncate(members);
    best
}

/// The first tuning slot of generation `g`'s offspring tuning: above every slot of the final tuning (which
/// starts at 0 and tunes far fewer than 2³² members), and apart for every generation, so its episode seeds and
/// strategy streams are its own.
pub fn offspring_stream(g: u32) -> u64 {
    (u64::from(g) + 1) << 32
}

impl TuningConfig {
    /// Whether tuning is off (then the configuration file leaves the section out, as before it existed).
    pub(crate) fn is_off(&self) -> bool {
        self.members == 0
    }

    /// The most episodes the tuning can spend: per member, two candidates per comparison ((1+1)), or
    /// `population` candidates per iteration and the final mean's measure (CMA-ES).
    pub fn max_episodes(&self) -> u64 {
        let e = u64::from(self.episodes);
        let per_member = match self.strategy {
            Strategy::OnePlusOne => u64::from(self.iterations).saturating_mul(2 * e),
            Strategy::Cmaes => u64::from(self.iterations)
                .saturating_mul(self.population as u64)
                .saturating_add(1)
                .saturating_mul(e),
        };
        (self.members as u64).saturating_mul(per_member)
    }

    /// Checks the section; the error names the key, its value and what is allowed.
    pub(crate) fn validate(&self) -> Result<(), Invalid> {
        bound("tuning.members", self.members as u64, 0)?;
        if self.is_off() {
            return Ok(());
        }
        check_strategy(["tuning.iterations", "tuning.episodes", "tuning.sigma"], self)?;
        match self.strategy {
            Strategy::Cmaes => bound("tuning.population", self.population as u64, 4),
            Strategy::OnePlusOne if self.population != DEFAULT_TUNING_POPULATION => Err(Invalid::new(
                "tuning.population",
                &self.population,
                "is CMA-ES's: it needs tuning.strategy = \"cmaes\"",
            )),
            Strategy::OnePlusOne => Ok(()),
        }
    }
}

/// The (1+1) evolution strategy with the 1/5th success rule (module doc), as ask and tell.
#[derive(Clone, Debug)]
pub struct OnePlusOne {
    /// The parent's constants.
    x: Vec<f64>,
    /// The per-constant step scales.
    scale: Vec<f64>,
    /// The step size.
    sigma: f64,
    /// Where the mutations come from.
    rng: PortableRng,
}

impl OnePlusOne {
    /// A strategy starting at `x0` with step size `sigma` and the random stream `rng`.
    pub(crate) fn new(x0: &[f64], sigma: f64, rng: PortableRng) -> OnePlusOne {
        OnePlusOne {
            x: x0.to_vec(),
            scale: x0.iter().map(|v| v.abs().max(MIN_SCALE)).collect(),
            sigma,
            rng,
        }
    }

    /// The parent's constants.
    pub fn parent(&self) -> &[f64] {
        &self.x
    }

    /// The step size.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// A child of the parent (one normal draw per constant, in order). A coordinate that would not be finite
    /// keeps the parent's value.
    pub(crate) fn propose(&mut self) -> Vec<f64> {
        let sigma = self.sigma;
        let rng = &mut self.rng;
        self.x
            .iter()
            .zip(&self.scale)
            .map(|(&x, &d)| {
                let y = x + sigma * d * normal(rng);
                if y.is_finite() { y } else { x }
            })
            .collect()
    }

    /// The outcome of comparing `child` with the parent on common episodes: a strictly higher child score
    /// replaces the parent. Returns whether it did. A score that is not a number never wins.
    pub(crate) fn tell(&mut self, child: Vec<f64>, parent_score: f64, child_score: f64) -> bool {
        let success = child_score > parent_score || (parent_score.is_nan() && !child_score.is_nan());
        if success {
            self.x = child;
            self.sigma *= success_factor();
        } else {
            self.sigma *= success_factor().powf(-0.25);
        }
        success
    }
}

/// Maximises `objective` from `x0` with `iterations` comparisons of [`OnePlusOne`]; `objective(t, parent,
/// child)` scores both candidates of comparison `t` (with common random numbers, if it is noisy) and returns
/// `(parent score, child score)`. Returns the final parent.
pub fn maximise(
    x0: &[f64],
    sigma: f64,
    rng: PortableRng,
    iterations: u32,
    mut objective: impl FnMut(u32, &[f64], &[f64]) -> (f64, f64),
) -> Vec<f64> {
    let mut es = OnePlusOne::new(x0, sigma, rng);
    for t in 0..iterations {
        let child = es.propose();
        let (p, c) = objective(t, es.parent(), &child);
        es.tell(child, p, c);
    }
    es.parent().to_vec()
}

/// One member after tuning.
#[derive(Clone, Debug)]
pub struct Tuned<G> {
    /// Which of the targets it came from (index into [`tune`]'s `targets`).
    pub origin: usize,
    /// The genome with its tuned constants.
    pub genome: G,
    /// Its returns in the last comparison it played ((1+1): the tuning's estimate, biased upward by the
    /// acceptance, so the pick compares validation means instead), or on the final mean's fresh episodes
    /// (CMA-ES).
    pub stats: ReturnStats,
}

/// A genome and its compiled code.
type Compiled<G> = (G, Arc<PolicyCode>);

/// A member being tuned.
struct Slot<G> {
    /// Index into the targets.
    origin: usize,
    /// The strategy.
    es: OnePlusOne,
    /// The parent's genome and code.
    parent: Compiled<G>,
    /// The parent's returns in its last comparison.
    parent_stats: ReturnStats,
    /// Whether any child was accepted.
    moved: bool,
}

/// Tunes the constants of each of `targets` (genomes compiled for `shape`) as the module doc says (target `i`
/// is tuning slot `stream + i`: the final tuning's stream is 0, a generation's [`offspring_stream`]), through
/// `simulate` (one batch per iteration, every member's candidates in it: for (1+1) the parent first, then the
/// child); a target without constants is skipped. Returns the members whose constants changed, in target order,
/// and what was spent. `simulate` returns one result per job, in job order.
pub fn tune<G: Genome, E>(
    targets: &[&G],
    shape: &Shape,
    cfg: &TuningConfig,
    run_seed: u64,
    stream: u64,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<(Vec<Tuned<G>>, Spend), E> {
    match cfg.strategy {
        Strategy::OnePlusOne => tune_one_plus_one(targets, shape, cfg, run_seed, stream, simulate),
        Strategy::Cmaes => tune_cmaes(targets, shape, cfg, run_seed, stream, simulate),
    }
}

/// [`tune`] with [`OnePlusOne`].
fn tune_one_plus_one<G: Genome, E>(
    targets: &[&G],
    shape: &Shape,
    cfg: &TuningConfig,
    run_seed: u64,
    stream: u64,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<(Vec<Tuned<G>>, Spend), E> {
    let mut slots: Vec<Slot<G>> = Vec::new();
    for (origin, g) in targets.iter().enumerate() {
        let x0 = g.constants();
        let Ok(program) = g.compile(shape) else { continue };
        if x0.is_empty() {
            continue;
        }
        slots.push(Slot {
            origin,
            es: OnePlusOne::new(&x0, cfg.sigma, seeds::tuning_rng(run_seed, stream + origin as u64)),
            parent: ((*g).clone(), Arc::new(PolicyCode::new(program.encode()))),
            parent_stats: ReturnStats::default(),
            moved: false,
        });
    }
    let mut spend = Spend::default();
    let e = u64::from(cfg.episodes);
    for t in 0..cfg.iterations {
        // Each slot's child, compiled (a child that does not compile is a failed comparison, not simulated).
        let children: Vec<(Vec<f64>, Option<Compiled<G>>)> = slots
            .iter_mut()
            .map(|s| {
                let x = s.es.propose();
                let compiled = s.parent.0.with_constants(&x).and_then(|g| {
                    let code = g.compile(shape).ok()?.encode();
                    Some((g, Arc::new(PolicyCode::new(code))))
                });
                (x, compiled)
            })
            .collect();
        let mut jobs = Vec::new();
        for (s, (_, child)) in slots.iter().zip(&children) {
            let codes = std::iter::once(&s.parent.1).chain(child.as_ref().map(|c| &c.1));
            for code in codes {
                jobs.extend((0..e).map(|i| EpisodeJob {
                    policy: code.clone(),
                    seed: seeds::tuning_seed(run_seed, stream + s.origin as u64, u64::from(t), i),
                    descriptor_indices: Vec::new(),
                }));
            }
        }
        if jobs.is_empty() {
            break;
        }
        let results = simulate(jobs)?;
        spend.batches += 1;
        let mut at = 0usize;
        let mut take = |n: u64| {
            let st = spend.played(&results[at..at + n as usize]);
            at += n as usize;
            st
        };
        let score = |st: &ReturnStats| if st.is_valid() { st.mean } else { f64::NEG_INFINITY };
        for (s, (x, child)) in slots.iter_mut().zip(children) {
            let parent_stats = take(e);
            let Some(child) = child else {
                s.es.tell(x, score(&parent_stats), f64::NEG_INFINITY);
                s.parent_stats = parent_stats;
                continue;
            };
            let child_stats = take(e);
            if s.es.tell(x, score(&parent_stats), score(&child_stats)) {
                s.parent = child;
                s.parent_stats = child_stats;
                s.moved = true;
            } else {
                s.parent_stats = parent_stats;
            }
        }
    }
    let tuned = slots
        .into_iter()
        .filter(|s| s.moved && s.parent_stats.is_valid() && s.parent_stats.n > 0)
        .map(|s| Tuned {
            origin: s.origin,
            genome: s.parent.0,
            stats: s.parent_stats,
        })
        .collect();
    Ok((tuned, spend))
}

/// A member being tuned by CMA-ES.
struct CmaSlot<'a, G> {
    /// Index into the targets.
    origin: usize,
    /// The strategy, over the constants divided by `scale`.
    es: Cmaes,
    /// Where it started (the target's constants divided by `scale`): a mean still there did not move.
    u0: Vec<f64>,
    /// The target.
    start: &'a G,
    /// The per-constant scales `d_i` (module doc).
    scale: Vec<f64>,
}

impl<G: Genome> CmaSlot<'_, G> {
    /// The genome and code of the point `u` of the strategy's space (constants `u_i · d_i`); `None` when it
    /// does not compile.
    fn compile(&self, u: &[f64], shape: &Shape) -> Option<Compiled<G>> {
        let x: Vec<f64> = u.iter().zip(&self.scale).map(|(u, d)| u * d).collect();
        let g = self.start.with_constants(&x)?;
        let code = g.compile(shape).ok()?.encode();
        Some((g, Arc::new(PolicyCode::new(code))))
    }
}

/// The jobs of `e` episodes of `code` on the seeds of iteration `t` of tuning slot `slot`.
fn episodes_of(code: &Arc<PolicyCode>, run_seed: u64, slot: u64, t: u32, e: u64) -> impl Iterator<Item = EpisodeJob> {
    (0..e).map(move |i| EpisodeJob {
        policy: code.clone(),
        seed: seeds::tuning_seed(run_seed, slot, u64::from(t), i),
        descriptor_indices: Vec::new(),
    })
}

/// [`tune`] with [`Cmaes`]: per iteration `t`, every member's `population` candidates play the episodes of
/// [`seeds::tuning_seed`]`(run, slot, t, ·)` (common within the member's iteration, fresh in each), ranked by
/// mean return; then each member's final mean plays the seeds of iteration `iterations`, fresh for it, and that
/// unbiased measure is the tuned policy's training estimate. A member whose mean did not move, or does not
/// compile, is left out.
fn tune_cmaes<G: Genome, E>(
    targets: &[&G],
    shape: &Shape,
    cfg: &TuningConfig,
    run_seed: u64,
    stream: u64,
    simulate: &mut dyn FnMut(Vec<EpisodeJob>) -> Result<Vec<EpisodeResult>, E>,
) -> Result<(Vec<Tuned<G>>, Spend), E> {
    let mut slots: Vec<CmaSlot<G>> = Vec::new();
    for (origin, g) in targets.iter().enumerate() {
        let x0 = g.constants();
        if x0.is_empty() || g.compile(shape).is_err() {
            continue;
        }
        let scale: Vec<f64> = x0.iter().map(|v| v.abs().max(MIN_SCALE)).collect();
        let u0: Vec<f64> = x0.iter().zip(&scale).map(|(x, d)| x / d).collect();
        slots.push(CmaSlot {
            origin,
            es: Cmaes::new(
                &u0,
                cfg.sigma,
                cfg.population,
                seeds::tuning_rng(run_seed, stream + origin as u64),
            ),
            start: g,
            scale,
            u0,
        });
    }
    let mut spend = Spend::default();
    let e = u64::from(cfg.episodes);
    for t in 0..cfg.iterations {
        let candidates: Vec<Vec<Option<Compiled<G>>>> = slots
            .iter_mut()
            .map(|s| {
                let asked = s.es.ask();
                asked.iter().map(|u| s.compile(u, shape)).collect()
            })
            .collect();
        let mut jobs = Vec::new();
        for (s, cands) in slots.iter().zip(&candidates) {
            for (_, code) in cands.iter().flatten() {
                jobs.extend(episodes_of(code, run_seed, stream + s.origin as u64, t, e));
            }
        }
        if jobs.is_empty() {
            break;
        }
        let results = simulate(jobs)?;
        spend.batches += 1;
        let mut at = 0usize;
        for (s, cands) in slots.iter_mut().zip(&candidates) {
            let scores: Vec<f64> = cands
                .iter()
                .map(|c| match c {
                    None => f64::NEG_INFINITY,
                    Some(_) => {
                        let st = spend.played(&results[at..at + e as usize]);
                        at += e as usize;
                        if st.is_valid() { st.mean } else { f64::NEG_INFINITY }
                    }
                })
                .collect();
            s.es.tell(&scores);
        }
    }
    // Each member's final mean, where it moved and compiles, measured on fresh common episodes.
    let finals: Vec<(usize, Compiled<G>)> = slots
        .iter()
        .enumerate()
        .filter_map(|(k, s)| {
            // Compared where the strategy works: `(x / d)·d` need not give `x` back to the bit.
            if s.es.mean() == s.u0.as_slice() {
                return None;
            }
            Some((k, s.compile(s.es.mean(), shape)?))
        })
        .collect();
    let mut jobs = Vec::new();
    for (k, (_, code)) in &finals {
        jobs.extend(episodes_of(
            code,
            run_seed,
            stream + slots[*k].origin as u64,
            cfg.iterations,
            e,
        ));
    }
    if jobs.is_empty() {
        return Ok((Vec::new(), spend));
    }
    let results = simulate(jobs)?;
    spend.batches += 1;
    let mut at = 0usize;
    let mut tuned = Vec::new();
    for (k, (genome, _)) in finals {
        let stats = spend.played(&results[at..at + e as usize]);
        at += e as usize;
        if stats.is_valid() && stats.n > 0 {
            tuned.push(Tuned {
                origin: slots[k].origin,
                genome,
                stats,
            });
        }
    }
    Ok((tuned, spend))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gprl_core::rng::rng_from_seed;

    /// A concave quadratic with its maximum 0 at (3, −2).
    fn quadratic(x: &[f64]) -> f64 {
        -((x[0] - 3.0).powi(2) + (x[1] + 2.0).powi(2))
    }

    #[test]
    fn the_strategy_climbs_a_quadratic_to_its_maximum() {
        let best = maximise(&[0.0, 0.0], 0.5, rng_from_seed(1), 300, |_, p, c| {
            (quadratic(p), quadratic(c))
        });
        assert!((best[0] - 3.0).abs() < 1e-3 && (best[1] + 2.0).abs() < 1e-3, "{best:?}");
    }

    #[test]
    fn common_random_numbers_cancel_noise_shared_by_both_candidates() {
        // Each comparison adds the same large offset to both candidates (the episodes' initial states): the
        // strategy sees only the difference and climbs as without noise.
        let noise = |t: u32| 1000.0 * normal(&mut rng_from_seed(u64::from(t)));
        let with_crn = maximise(&[0.0, 0.0], 0.5, rng_from_seed(1), 300, |t, p, c| {
            (quadratic(p) + noise(t), quadratic(c) + noise(t))
        });
        let without = maximise(&[0.0, 0.0], 0.5, rng_from_seed(1), 300, |_, p, c| {
            (quadratic(p), quadratic(c))
        });
        assert_eq!(with_crn, without);
        // Independent noise of the same size for each candidate: the comparisons are coin flips.
        let independent = maximise(&[0.0, 0.0], 0.5, rng_from_seed(1), 300, |t, p, c| {
            (quadratic(p) + noise(2 * t), quadratic(c) + noise(2 * t + 1))
        });
        assert!(quadratic(&independent) < -0.1, "{independent:?}");
    }

    #[test]
    fn sigma_follows_the_one_fifth_rule() {
        let mut es = OnePlusOne::new(&[1.0], 1.0, rng_from_seed(0));
        // One success and four failures leave σ where it was.
        let c = es.propose();
        assert!(es.tell(c, 0.0, 1.0));
        for _ in 0..4 {
            let c = es.propose();
            assert!(!es.tell(c, 1.0, 1.0), "a tie keeps the parent");
        }
        assert!((es.sigma() - 1.0).abs() < 1e-12, "{}", es.sigma());
        let c = es.propose();
        assert!(!es.tell(c, 0.0, f64::NAN), "NaN never wins");
    }

    #[test]
    fn the_configuration_names_its_bad_keys() {
        let on = TuningConfig {
            members: 2,
            ..TuningConfig::default()
        };
        assert!(on.validate().is_ok());
        assert_eq!(on.max_episodes(), 2 * 40 * 64);
        for (cfg, key) in [
            (
                TuningConfig {
                    iterations: 0,
                    ..on.clone()
                },
                "tuning.iterations",
            ),
            (
                TuningConfig {
                    episodes: 0,
                    ..on.clone()
                },
                "tuning.episodes",
            ),
            (
                TuningConfig {
                    sigma: f64::NAN,
                    ..on.clone()
                },
                "tuning.sigma",
            ),
            (
                TuningConfig {
                    members: 1_000_000,
                    ..on.clone()
                },
                "tuning.members",
            ),
        ] {
            assert_eq!(cfg.validate().unwrap_err().key, key);
        }
        // CMA-ES: its own count of episodes, and its population is checked; the (1+1) strategy refuses one.
        let cma = TuningConfig {
            strategy: Strategy::Cmaes,
            population: 6,
            ..on.clone()
        };
        assert!(cma.validate().is_ok());
        assert_eq!(cma.max_episodes(), 2 * (40 * 6 + 1) * 32);
        for (cfg, key) in [
            (
                TuningConfig {
                    population: 3,
                    ..cma.clone()
                },
                "tuning.population",
            ),
            (
                TuningConfig {
                    population: 6,
                    ..on.clone()
                },
                "tuning.population",
            ),
        ] {
            assert_eq!(cfg.validate().unwrap_err().key, key);
        }
        // Off, the other keys are not looked at.
        assert!(
            TuningConfig {
                members: 0,
                iterations: 0,
                ..on
            }
            .validate()
            .is_ok()
        );
    }
}
