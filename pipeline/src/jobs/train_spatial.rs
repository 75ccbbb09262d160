//! The spatial family's train job: the shards of a snapshot at the spatial model's input size
//! (built if missing; the same pairs and split as the paper family's), the spatial model trained
//! on them, and its card.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use ropeline_schemas::Split;
use ropeline_shard::ShardConfig;
use ropeline_train::spatial::train::{SpatialState, train_spatial};
use ropeline_train::spatial::{SpatialProgress, SpatialTrainConfig};
use ropeline_train::{RunLimits, StopReason};

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport, open_store, shard};

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialTrainJob {
    pub model_dir: PathBuf,
    pub train: SpatialTrainConfig,
    pub shard_dir: Option<PathBuf>,
    pub snapshot: Option<u64>,
    pub max_minutes: Option<f64>,
}

/// The trained spatial model's card and why training stopped.
#[derive(Debug, Clone)]
pub struct SpatialTrained {
    pub model_dir: PathBuf,
    pub card: SpatialState,
    pub stop: StopReason,
}

impl JobReport for SpatialTrained {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &SpatialTrainJob, config: &Config, ctx: &JobContext) -> Result<SpatialTrained> {
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let shards_root = shard::shards_root(root, job.shard_dir.clone())?;
    let shard_cfg = ShardConfig {
        input_size: job.train.model.input_size,
        ..config.shard.shard_config()
    };
    let set = shard::ensure(&store, job.snapshot, &shard_cfg, &shards_root)?.set;
    ctx.say(format!(
        "training the spatial model ({0}×{0}) on shard set {1} (snapshot {2}, {3} train / {4} val pairs) -> {5}",
        job.train.model.input_size,
        set.id(),
        set.manifest().snapshot,
        set.samples(Split::Train),
        set.samples(Split::Val),
        job.model_dir.display()
    ));
    let started = Instant::now();
    let bar = crate::progress::bar(0, "train");
    let mut on_progress = |p: &SpatialProgress| {
        bar.set_length(p.steps_per_epoch);
        bar.set_position(p.step_in_epoch);
        bar.set_message(format!(
            "epoch {}/{} loss pick {:.3} θ {:.3} len {:.3} · {:.1} samples/s",
            p.epoch + 1,
            p.max_epochs,
            p.loss.pick,
            p.loss.theta,
            p.loss.length,
            p.samples_per_s
        ));
    };
    let limits = RunLimits {
        max_minutes: job.max_minutes,
        ..RunLimits::default()
    };
    let outcome = train_spatial(&set, &job.train, &job.model_dir, limits, &mut on_progress)
        .with_context(|| format!("training the spatial model into {}", job.model_dir.display()))?;
    bar.finish_and_clear();
    let card = outcome.state;
    match outcome.stop {
        StopReason::TimeLimit => ctx.say(format!(
            "stopped at --max-minutes after {:.1} min with a checkpoint; run the same command to continue",
            started.elapsed().as_secs_f64() / 60.0
        )),
        StopReason::AlreadyFinished => ctx.say(format!("already trained ({}); nothing to do", job.model_dir.display())),
        StopReason::Aborted => bail!("training was aborted"),
        StopReason::EarlyStopping | StopReason::MaxEpochs => {}
    }
    for line in summary_lines(&card) {
        ctx.say(line);
    }
    ctx.say(format!("model and card in {}", job.model_dir.display()));
    Ok(SpatialTrained {
        model_dir: job.model_dir.clone(),
        card,
        stop: outcome.stop,
    })
}

/// One line per epoch, and the pairs the training dropped or shifted.
fn summary_lines(card: &SpatialState) -> Vec<String> {
    let mut lines: Vec<String> = card
        .history
        .iter()
        .map(|e| {
            format!(
                "epoch {:>3}  train loss {:.3}  val loss {:.3} (pick {:.3}, θ {:.3}, len {:.3})  \
                 decoded error: pick {:.2} px (median {:.2}), θ {:.1}°, length {:.1} mm  {:.1} samples/s",
                e.epoch + 1,
                e.train_loss.total(),
                e.val_loss.total(),
                e.val_loss.pick,
                e.val_loss.theta,
                e.val_loss.length,
                e.val_error.pick_mean_px,
                e.val_error.pick_median_px,
                e.val_error.theta_mean_deg,
                e.val_error.length_mean_mm,
                e.samples_per_s
            )
        })
        .collect();
    let (t, v) = (card.train_pairs, card.val_pairs);
    lines.push(format!(
        "pairs: train {} kept, {} dropped (nothing moved), {} shifted ({} shifts refused); validation {} kept, {} dropped",
        t.kept, t.unmoved, t.shifted, t.shift_refused, v.kept, v.unmoved
    ));
    if let Some(best) = &card.best {
        lines.push(format!("best epoch {}", best.epoch + 1));
    }
    lines
}
