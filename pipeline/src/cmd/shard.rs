//! `ropeline shard [--input-size N] [--samples-per-shard N] [--seed N] [--sources random,active]
//! [--exclude-flagged] [--shard-dir DIR] [--snapshot N]`: the training and validation shards of a
//! snapshot for the inverse model. Also the helpers `ropeline train` builds its shards with.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_schemas::{Source, Split};
use ropeline_shard::{BuildOutcome, ShardConfig};
use ropeline_store::{SnapshotId, Store};

use crate::Outcome;
use crate::config::Config;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Side of the square model input, pixels (default: `[shard] input_size`).
    #[arg(long)]
    pub input_size: Option<u32>,
    /// Samples per shard file (default: `[shard] samples_per_shard`).
    #[arg(long)]
    pub samples_per_shard: Option<u32>,
    /// Seed of the build-time shuffle (default: `[shard] seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Comma-separated sources of the transitions to use: random, active, demo.
    #[arg(long, value_delimiter = ',', default_value = "random,active")]
    pub sources: Vec<String>,
    /// Drop transitions with a quality flag (by default they are kept, as in the paper).
    #[arg(long)]
    pub exclude_flagged: bool,
    /// Where shard sets live (default: `<store root>/_shards` for a local store).
    #[arg(long)]
    pub shard_dir: Option<PathBuf>,
    /// Snapshot to shard (default: the latest).
    #[arg(long)]
    pub snapshot: Option<u64>,
}

pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    let root = config.store.root.as_str();
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    let dir = shards_root(root, args.shard_dir.clone())?;
    let mut cfg = shard_config(config);
    if let Some(n) = args.input_size {
        cfg.input_size = n;
    }
    if let Some(n) = args.samples_per_shard {
        cfg.samples_per_shard = n;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    cfg.sources = parse_sources(&args.sources)?;
    cfg.exclude_flagged = args.exclude_flagged;
    let start = std::time::Instant::now();
    let out = ensure_shards_at(&store, args.snapshot, &cfg, &dir)?;
    let set = &out.set;
    let m = set.manifest();
    println!(
        "shard set {} of snapshot {}: {}",
        set.id(),
        m.snapshot,
        set.dir().display()
    );
    for split in [Split::Train, Split::Val] {
        println!(
            "  {:<5} {} samples in {} shards of up to {} ({}x{} px)",
            split.as_str(),
            set.samples(split),
            m.split(split).shards.len(),
            m.samples_per_shard,
            m.input_size,
            m.input_size
        );
    }
    println!(
        "  skipped {} transitions (missing or undecodable frames); filtered out {} of other sources, {} flagged",
        m.skipped.len(),
        m.filtered.other_source,
        m.filtered.flagged
    );
    for s in m.skipped.iter().take(5) {
        println!("    {}: {}", s.transition_id, s.reason);
    }
    if m.skipped.len() > 5 {
        println!("    ... and {} more (see manifest.json)", m.skipped.len() - 5);
    }
    if out.created {
        println!("created in {:.1} s", start.elapsed().as_secs_f64());
    } else {
        println!("unchanged: an identical set already exists");
    }
    Ok(Outcome::Success)
}

fn parse_sources(names: &[String]) -> Result<Vec<Source>> {
    names
        .iter()
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .map(|s| Source::parse(s).with_context(|| format!("--sources: {s:?} is not random, active or demo")))
        .collect()
}

/// The shard configuration of `[shard]` (other keys at their defaults), before any flags.
pub fn shard_config(config: &Config) -> ShardConfig {
    config.shard.shard_config()
}

/// Where shard sets live: `explicit` if given, else `<store root>/_shards` for a local store.
pub fn shards_root(store_root: &str, explicit: Option<PathBuf>) -> Result<PathBuf> {
    if let Some(d) = explicit {
        return Ok(d);
    }
    let local = store_root.strip_prefix("file://").unwrap_or(store_root);
    if local.contains("://") {
        bail!("the store root {store_root} is not a local directory; pass --shard-dir for the shard files");
    }
    Ok(Path::new(local).join("_shards"))
}

/// The shard set of the store's latest snapshot with `cfg` under `shards_root`, built unless an
/// identical one exists (then `created` is false).
pub fn ensure_shards(store: &Store, cfg: &ShardConfig, shards_root: &Path) -> Result<BuildOutcome> {
    ensure_shards_at(store, None, cfg, shards_root)
}

/// [`ensure_shards`] of snapshot `snapshot` (the latest when `None`).
pub fn ensure_shards_at(
    store: &Store,
    snapshot: Option<u64>,
    cfg: &ShardConfig,
    shards_root: &Path,
) -> Result<BuildOutcome> {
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
