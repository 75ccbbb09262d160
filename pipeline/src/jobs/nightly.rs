//! The nightly job: ingest → index build (incremental) → shard → train on whatever is new, each
//! step the same job function its own verb runs, under its own lock and log, and each a no-op
//! where nothing changed.
//!
//! Ingest's damage (exit 3: everything recoverable committed) does not stop the chain: the rest
//! runs on what was committed, and the chain then ends with 3 so the damage is not missed. Any
//! other failure stops the chain with that step's error; a step that finds its job already
//! running stops it with [`Locked`](crate::jobs::Locked) (exit 4).

use std::path::PathBuf;

use anyhow::Result;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::index::{IndexBuildJob, IndexBuilt};
use crate::jobs::ingest::IngestJob;
use crate::jobs::shard::ShardJob;
use crate::jobs::train::{TrainJob, Trained};
use crate::jobs::{self, JobContext, JobReport, RunOptions, run_within};

/// One nightly run.
#[derive(Debug, Clone, PartialEq)]
pub struct NightlyJob {
    /// The raw logs' folders, files or URLs.
    pub raw: Vec<String>,
    pub model_dir: PathBuf,
    /// Bounds the training step to a scheduled slot; the next night continues.
    pub max_minutes: Option<f64>,
    pub options: RunOptions,
}

/// What each step produced.
#[derive(Debug)]
pub struct NightlyReport {
    /// Ingest found damaged input (it committed everything recoverable).
    pub ingest_damage: bool,
    pub snapshot: u64,
    pub index: IndexBuilt,
    pub shard_set: String,
    pub trained: Trained,
}

impl JobReport for NightlyReport {
    fn outcome(&self) -> Outcome {
        if self.ingest_damage {
            Outcome::ProblemsFound
        } else {
            Outcome::Success
        }
    }
}

pub fn run(job: &NightlyJob, config: &Config, ctx: &JobContext) -> Result<NightlyReport> {
    let opts = job.options;
    let ingest = IngestJob {
        inputs: job.raw.clone(),
        force: false,
        report: None,
        progress: false,
        partition: None,
        ros2: Default::default(),
    };
    let ingested = run_within(ctx, "ingest", config, opts, |c| jobs::ingest::run(&ingest, config, c))?.report;
    let index = IndexBuildJob {
        index_dir: None,
        incremental: true,
    };
    let index = run_within(ctx, "index-build", config, opts, |c| {
        jobs::index::run(&index, config, c)
    })?
    .report;
    let shard = ShardJob {
        config: config.shard.shard_config(),
        shard_dir: None,
        snapshot: None,
    };
    let sharded = run_within(ctx, "shard", config, opts, |c| jobs::shard::run(&shard, config, c))?.report;
    let train = TrainJob {
        model_dir: job.model_dir.clone(),
        train: config.train.train_config(&Default::default())?,
        shard_dir: None,
        snapshot: None,
        max_minutes: job.max_minutes,
        baseline: true,
    };
    let trained = run_within(ctx, "train", config, opts, |c| jobs::train::run(&train, config, c))?.report;
    let report = NightlyReport {
        ingest_damage: ingested.outcome() == Outcome::ProblemsFound,
        snapshot: ingested.snapshot,
        index,
        shard_set: sharded.outcome.set.id().to_string(),
        trained,
    };
    if report.ingest_damage {
        eprintln!("nightly: done, but ingest found damaged input (exit 3; see its log)");
    }
    Ok(report)
}
