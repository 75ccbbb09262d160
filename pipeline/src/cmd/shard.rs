//! `ropeline shard [--input-size N] [--samples-per-shard N] [--seed N] [--sources random,active]
//! [--exclude-flagged] [--pick-grid image|workspace] [--shard-dir DIR] [--snapshot N]`: flags into a [`ShardJob`]
//! (`crate::jobs::shard`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use ropeline_schemas::Source;

use crate::config::Config;
use crate::jobs::shard::ShardJob;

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
    /// What the pick classes are cells of: image (the paper's grid) or workspace (where the
    /// snapshot's picks lie; default: `[shard] pick_grid`).
    #[arg(long)]
    pub pick_grid: Option<ropeline_shard::PickGrid>,
    /// Where shard sets live (default: `<store root>/_shards` for a local store).
    #[arg(long)]
    pub shard_dir: Option<PathBuf>,
    /// Snapshot to shard (default: the latest).
    #[arg(long)]
    pub snapshot: Option<u64>,
}

impl Args {
    pub fn job(&self, config: &Config) -> Result<ShardJob> {
        let mut cfg = config.shard.shard_config();
        if let Some(n) = self.input_size {
            cfg.input_size = n;
        }
        if let Some(n) = self.samples_per_shard {
            cfg.samples_per_shard = n;
        }
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        cfg.sources = parse_sources(&self.sources)?;
        cfg.exclude_flagged = self.exclude_flagged;
        if let Some(g) = self.pick_grid {
            cfg.pick_grid = g;
        }
        Ok(ShardJob {
            config: cfg,
            shard_dir: self.shard_dir.clone(),
            snapshot: self.snapshot,
        })
    }
}

fn parse_sources(names: &[String]) -> Result<Vec<Source>> {
    names
        .iter()
        .map(|s| s.trim())
        .filter(|s| !s.is_empty())
        .map(|s| Source::parse(s).with_context(|| format!("--sources: {s:?} is not random, active or demo")))
        .collect()
}
