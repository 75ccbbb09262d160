//! `ropeline nightly`: flags into a [`NightlyJob`] (`crate::jobs::nightly`): ingest → index build
//! (incremental) → shard → train, each step under its own lock and log.

use std::path::PathBuf;

use crate::config::Config;
use crate::jobs::RunOptions;
use crate::jobs::nightly::NightlyJob;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// The raw logs to ingest: files, folders searched for `*.mcap`, or object-store URLs.
    #[arg(required = true)]
    pub raw: Vec<String>,
    /// Model directory (default `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Bound the training step to this many minutes (it continues the next night).
    #[arg(long)]
    pub max_minutes: Option<f64>,
}

impl Args {
    pub fn job(&self, config: &Config, options: RunOptions) -> NightlyJob {
        NightlyJob {
            raw: self.raw.clone(),
            model_dir: self
                .model_dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(&config.train.model_dir)),
            max_minutes: self.max_minutes,
            options,
        }
    }
}
