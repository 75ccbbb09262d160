//! The index-build job: the nearest-neighbour index of the latest snapshot's transitions.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use ropeline_index::{KnnIndex, build, build_incremental};
use ropeline_store::{SideFolder, StoreLayout};

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport, open_store};

/// What to build.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct IndexBuildJob {
    /// Where index files live (default `<store>/_indexes`).
    pub index_dir: Option<PathBuf>,
    /// Start from the newest existing index and copy only the transitions it lacks.
    pub incremental: bool,
}

impl IndexBuildJob {
    /// The index folder of `root` for this job.
    pub fn dir(&self, root: &str) -> Result<PathBuf> {
        Ok(StoreLayout::of(root).dir_or(SideFolder::Indexes, self.index_dir.clone(), "--index-dir")?)
    }
}

/// The index written.
#[derive(Debug, Clone, PartialEq)]
pub struct IndexBuilt {
    pub path: PathBuf,
    pub snapshot: u64,
    pub transitions: usize,
    /// Transitions copied from the previous index.
    pub reused: usize,
}

impl JobReport for IndexBuilt {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &IndexBuildJob, config: &Config, ctx: &JobContext) -> Result<IndexBuilt> {
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let dir = job.dir(root)?;
    let snap = store.latest_snapshot()?;
    let previous = if job.incremental {
        ropeline_index::build::latest_in(&dir)
    } else {
        None
    };
    let start = Instant::now();
    let (index, reused) = match previous {
        Some((_, path)) => {
            let prev = KnnIndex::load(&path)?;
            let n = prev.len();
            (build_incremental(&snap, Some(prev))?, n)
        }
        None => (build(&snap)?, 0),
    };
    let path = index.save(&dir)?;
    let built = IndexBuilt {
        path,
        snapshot: snap.id().0,
        transitions: index.len(),
        reused: reused.min(index.len()),
    };
    ctx.say(format!(
        "indexed {} transitions of snapshot {} ({} reused) in {:.1} s -> {}",
        built.transitions,
        built.snapshot,
        built.reused,
        start.elapsed().as_secs_f64(),
        built.path.display()
    ));
    Ok(built)
}
