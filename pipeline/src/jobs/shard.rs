//! The shard job: the training and validation shards of a snapshot for the inverse model, built
//! unless an identical set exists. Training and active rounds build their shards through
//! [`ensure`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use ropeline_schemas::Split;
use ropeline_shard::{BuildOutcome, ShardConfig};
use ropeline_store::{SideFolder, SnapshotId, Store, StoreLayout};

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport, open_store};

/// What to shard.
#[derive(Debug, Clone, PartialEq)]
pub struct ShardJob {
    pub config: ShardConfig,
    /// Where shard sets live (default `<store>/_shards`).
    pub shard_dir: Option<PathBuf>,
    /// Snapshot to shard (default: the latest).
    pub snapshot: Option<u64>,
}

/// The shard set, and whether this run built it.
pub struct Sharded {
    pub outcome: BuildOutcome,
}

impl JobReport for Sharded {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

/// Where shard sets of the store at `root` live: `explicit`, else `<store>/_shards`.
pub fn shards_root(root: &str, explicit: Option<PathBuf>) -> Result<PathBuf> {
    Ok(StoreLayout::of(root).dir_or(SideFolder::Shards, explicit, "--shard-dir")?)
}

/// The shard set of `snapshot` (the latest when `None`) with `cfg` under `shards_root`, built
/// unless an identical one exists (then `created` is false).
pub fn ensure(store: &Store, snapshot: Option<u64>, cfg: &ShardConfig, shards_root: &Path) -> Result<BuildOutcome> {
    let snap = match snapshot {
        Some(n) => store
            .snapshot(SnapshotId(n))
            .with_context(|| format!("opening snapshot {n} of {}", store.root()))?,
        None => store.latest_snapshot()?,
    };
    ropeline_shard::build(&snap, cfg, shards_root).with_context(|| {
        format!(
            "building the shards of snapshot {} under {}",
            snap.id(),
            shards_root.display()
        )
    })
}

pub fn run(job: &ShardJob, config: &Config, ctx: &JobContext) -> Result<Sharded> {
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let dir = shards_root(root, job.shard_dir.clone())?;
    let start = Instant::now();
    let out = ensure(&store, job.snapshot, &job.config, &dir)?;
    describe(&out, start.elapsed().as_secs_f64(), ctx);
    Ok(Sharded { outcome: out })
}

fn describe(out: &BuildOutcome, seconds: f64, ctx: &JobContext) {
    let set = &out.set;
    let m = set.manifest();
    ctx.say(format!(
        "shard set {} of snapshot {}: {}",
        set.id(),
        m.snapshot,
        set.dir().display()
    ));
    for split in [Split::Train, Split::Val] {
        ctx.say(format!(
            "  {:<5} {} samples in {} shards of up to {} ({}x{} px)",
            split.as_str(),
            set.samples(split),
            m.split(split).shards.len(),
            m.samples_per_shard,
            m.input_size,
            m.input_size
        ));
    }
    if !m.pick_region.is_whole_image() {
        let [x0, y0, x1, y1] = m.pick_region.to_array();
        ctx.say(format!(
            "  pick grid over the workspace: x {:.1}%..{:.1}%, y {:.1}%..{:.1}% of the image",
            100.0 * x0,
            100.0 * x1,
            100.0 * y0,
            100.0 * y1
        ));
    }
    ctx.say(format!(
        "  skipped {} transitions (missing or undecodable frames); filtered out {} of other sources, {} flagged",
        m.skipped.len(),
        m.filtered.other_source,
        m.filtered.flagged
    ));
    for s in m.skipped.iter().take(5) {
        ctx.say(format!("    {}: {}", s.transition_id, s.reason));
    }
    if m.skipped.len() > 5 {
        ctx.say(format!("    ... and {} more (see manifest.json)", m.skipped.len() - 5));
    }
    if out.created {
        ctx.say(format!("created in {seconds:.1} s"));
    } else {
        ctx.say("unchanged: an identical set already exists");
    }
}
