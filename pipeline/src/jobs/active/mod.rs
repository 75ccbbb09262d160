//! The active-round job: one round of active data collection end to end (Nair et al. 2017,
//! Section IV-E): pin the store's latest snapshot and the current model, collect toward goals of
//! the goal buffer with the model's actions, ingest the round's logs, build the next shards, train
//! the next model, and write the round's summary. It composes the ingest, shard and train jobs'
//! functions.
//!
//! Round `k` lives in `<rounds dir>/<k>/` (default `<store>/_rounds/<k>/`):
//! `state.json` (the pinned plan and each finished step, replaced atomically), `raw/` (the MCAP
//! logs; written into `raw.partial/` and renamed when the collection is complete), `model/` (the
//! next model, its card and checkpoints) and `summary.json` (written last: the round is finished).
//! Goal buffers live in `<store>/_goal_buffers/<id>/`.
//!
//! Rerunning a finished round does nothing. A round that stopped part way resumes at its first
//! unfinished step: an unfinished collection is thrown away and redone with the same seeds (so the
//! same logs), ingest skips logs already in the store, shard sets are found again by their id, and
//! training continues from its checkpoint.
//!
//! Test hook: `ROPELINE_FAILPOINT=active.kill_after_actions:<n>` SIGKILLs the process when the
//! policy is asked for action `n + 1`, in the middle of the collection.

mod layout;
mod options;
mod state;
mod steps;
mod summary;

use std::path::PathBuf;

use anyhow::{Result, bail};

pub use options::{GoalsFrom, RoundOptions, Target, TrainMode, TrainOptions};
pub use steps::KILL_FAILPOINT;
pub use summary::Summary;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport};
use layout::{RoundLayout, SUMMARY_FILE};

/// One round to run or resume.
#[derive(Debug, Clone, PartialEq)]
pub struct ActiveRoundJob {
    /// Round to run or resume (default: the one after the highest finished round).
    pub round: Option<u32>,
    /// Where rounds live (default `<store>/_rounds`).
    pub rounds_dir: Option<PathBuf>,
    /// Round 0's model, the parent of round 1.
    pub base_model: PathBuf,
    pub options: RoundOptions,
    pub progress: bool,
}

/// The round's summary, or `None` when it had already finished.
#[derive(Debug, Clone)]
pub struct RoundReport {
    pub round: u32,
    pub dir: PathBuf,
    pub summary: Option<Summary>,
}

impl JobReport for RoundReport {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &ActiveRoundJob, config: &Config, ctx: &JobContext) -> Result<RoundReport> {
    let layout = RoundLayout::new(job.rounds_dir.clone(), &job.base_model, config)?;
    let k = job.round.unwrap_or_else(|| layout.next_round());
    if k == 0 {
        bail!("round 0 is the random collection and its model; active rounds are numbered from 1");
    }
    let dir = layout.round_dir(k);
    if layout.finished(k) {
        ctx.say(format!(
            "round {k} is already finished ({}); nothing to do",
            dir.join(SUMMARY_FILE).display()
        ));
        return Ok(RoundReport {
            round: k,
            dir,
            summary: None,
        });
    }
    let mut state = steps::start_or_resume(&layout, config, k, job.options.clone(), ctx)?;
    let progress = job.progress;
    let collected = state::step(
        &mut state,
        &dir,
        |s| &mut s.collected,
        |s| steps::collect(s, &dir, progress, config.collect.rotate_bytes(), ctx),
    )?;
    let ingested = state::step(
        &mut state,
        &dir,
        |s| &mut s.ingested,
        |_| steps::ingest(&dir, config, progress, ctx),
    )?;
    let sharded = state::step(
        &mut state,
        &dir,
        |s| &mut s.sharded,
        |s| steps::shard(s, config, &ingested, ctx),
    )?;
    let trained = state::step(
        &mut state,
        &dir,
        |s| &mut s.trained,
        |s| steps::train(s, &dir, config, &ingested, ctx),
    )?;
    let summary = summary::summarise(&state, collected, ingested, sharded, trained)?;
    ropeline_store::fsutil::write_atomic(&dir.join(SUMMARY_FILE), &serde_json::to_vec_pretty(&summary)?)?;
    for line in summary::lines(&summary, &dir.join(SUMMARY_FILE)) {
        ctx.say(line);
    }
    Ok(RoundReport {
        round: k,
        dir,
        summary: Some(summary),
    })
}
