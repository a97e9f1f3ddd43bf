//! The one place that turns a run's configuration into types: its genome ([`crate::genome::GenomeKind::visit`])
//! and its search (`evolution.selection`, here). A caller hands a [`RunVisitor`] to [`fresh`] or [`restored`]
//! and gets the engine of the right genome and search, checked, to drive: the coordinator's train and resume do,
//! and so will any other driver of the engine. Another search is one more arm in [`with_search`].

use gprl_core::envs::EnvSpec;

use crate::checkpoint::{self, Checkpoint, CheckpointError};
use crate::config::{ConfigError, RunConfig, Selection};
use crate::genome::{Genome, GenomeVisitor};
use crate::run::{Engine, RunError};
use crate::search::Search;
use crate::search::map_elites::{MapElites, MapElitesConfig};
use crate::search::nsga2::MuPlusLambda;
use crate::search::tournament::MuPlusLambdaTournament;

/// What a caller does with the engine of a run, whichever its genome and search.
pub trait RunVisitor {
    /// What it returns.
    type Output;
    /// Drives `engine`.
    fn visit<G: Genome, S: Search<G>>(self, engine: Engine<G, S>) -> Self::Output;
}

/// What a caller does with a search for genome `G`, whichever it is.
pub(crate) trait SearchVisitor<G: Genome> {
    /// What it returns.
    type Output;
    /// Uses `search`.
    fn visit<S: Search<G>>(self, search: S) -> Self::Output;
}

/// The `[map_elites]` section of a MAP-Elites run, checked against its environment.
fn map_elites_section<'c>(cfg: &'c RunConfig, env: &EnvSpec) -> Result<&'c MapElitesConfig, ConfigError> {
    let m = cfg.map_elites.as_ref().ok_or_else(|| ConfigError::Invalid {
        key: "map_elites.features",
        value: "(none)".to_string(),
        message: "evolution.selection = \"map_elites\" needs a [map_elites] section".to_string(),
    })?;
    m.check_env(env)?;
    Ok(m)
}

/// Calls `visitor` with the search `cfg`'s `evolution.selection` names, built from its own sections, for genome
/// `G` in `env`.
pub(crate) fn with_search<G: Genome, V: SearchVisitor<G>>(
    cfg: &RunConfig,
    env: &EnvSpec,
    visitor: V,
) -> Result<V::Output, ConfigError> {
    let e = &cfg.evolution;
    Ok(match e.selection {
        Selection::Nsga2 => visitor.visit(MuPlusLambda::<G>::new(e)),
        Selection::Tournament => visitor.visit(MuPlusLambdaTournament::<G>::new(e)),
        Selection::MapElites => visitor.visit(MapElites::<G>::new(e, map_elites_section(cfg, env)?)),
    })
}

/// The engine of a fresh run of `cfg` in `env`, checked (configuration, environment, the initial population's
/// size), handed to `visitor`.
pub fn fresh<V: RunVisitor>(cfg: &RunConfig, env: &EnvSpec, visitor: V) -> Result<V::Output, RunError> {
    cfg.validate()?;
    if env.id != cfg.env.id {
        return Err(RunError::EnvMismatch(format!(
            "the configuration is for {} but the environment is {}",
            cfg.env.id, env.id
        )));
    }
    checkpoint::check_env(env).map_err(RunError::UnsupportedEnv)?;
    if cfg.evolution.selection == Selection::MapElites {
        map_elites_section(cfg, env)?;
    }
    cfg.genome.kind.visit(Fresh { cfg, env, visitor })
}

/// The engine of the run checkpointed as `ck`, restored, handed to `visitor`. The caller has checked the
/// checkpoint ([`Checkpoint::check`]) and its configuration.
pub fn restored<V: RunVisitor>(ck: Checkpoint, visitor: V) -> Result<V::Output, RunError> {
    check_genome(&ck)?;
    ck.genome.visit(Restored { ck, visitor })
}

/// That `ck`'s members are the genome its configuration names (a resumed run needs both to agree).
pub fn check_genome(ck: &Checkpoint) -> Result<(), CheckpointError> {
    if ck.genome == ck.config.genome.kind {
        return Ok(());
    }
    Err(CheckpointError::Inconsistent {
        problem: format!(
            "its members are {} genomes but its configuration's genome.kind is {}",
            ck.genome.as_str(),
            ck.config.genome.kind.as_str()
        ),
    })
}

/// [`fresh`] once the genome is known.
struct Fresh<'a, V> {
    /// The configuration.
    cfg: &'a RunConfig,
    /// The environment.
    env: &'a EnvSpec,
    /// The caller's visitor.
    visitor: V,
}

impl<V: RunVisitor> GenomeVisitor for Fresh<'_, V> {
    type Output = Result<V::Output, RunError>;

    fn visit<G: Genome>(self) -> Self::Output {
        with_search::<G, _>(
            self.cfg,
            self.env,
            FreshSearch {
                run: self,
                genome: std::marker::PhantomData,
            },
        )?
    }
}

/// [`fresh`] once the genome and the search are known.
struct FreshSearch<'a, G, V> {
    /// The run.
    run: Fresh<'a, V>,
    /// The genome type.
    genome: std::marker::PhantomData<G>,
}

impl<G: Genome, V: RunVisitor> SearchVisitor<G> for FreshSearch<'_, G, V> {
    type Output = Result<V::Output, RunError>;

    fn visit<S: Search<G>>(self, search: S) -> Self::Output {
        let engine = Engine::<G, S>::fresh(self.run.cfg.clone(), self.run.env.clone(), search)?;
        Ok(self.run.visitor.visit(engine))
    }
}

/// [`restored`] once the genome is known.
struct Restored<V> {
    /// The checkpoint.
    ck: Checkpoint,
    /// The caller's visitor.
    visitor: V,
}

impl<V: RunVisitor> GenomeVisitor for Restored<V> {
    type Output = Result<V::Output, RunError>;

    fn visit<G: Genome>(self) -> Self::Output {
        let (cfg, env) = (self.ck.config.clone(), self.ck.env.clone());
        with_search::<G, _>(
            &cfg,
            &env,
            RestoredSearch {
                run: self,
                genome: std::marker::PhantomData,
            },
        )?
    }
}

/// [`restored`] once the genome and the search are known.
struct RestoredSearch<G, V> {
    /// The run.
    run: Restored<V>,
    /// The genome type.
    genome: std::marker::PhantomData<G>,
}

impl<G: Genome, V: RunVisitor> SearchVisitor<G> for RestoredSearch<G, V> {
    type Output = Result<V::Output, RunError>;

    fn visit<S: Search<G>>(self, search: S) -> Self::Output {
        let engine = Engine::<G, S>::restored(self.run.ck, search)?;
        Ok(self.run.visitor.visit(engine))
    }
}
