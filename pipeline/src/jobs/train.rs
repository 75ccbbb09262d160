//! The train job: the shards of a snapshot (built if missing), the inverse model trained on them,
//! and the training card with the baselines measured on the same validation pairs.

use std::collections::{HashMap, HashSet};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use ropeline_index::{Filter, KnnIndex};
use ropeline_schemas::{ActionGrid, DiscreteAction, PickRegion, Split};
use ropeline_shard::{ReadOptions, ShardConfig, ShardSet};
use ropeline_store::Store;
use ropeline_train::metrics::{AccuracyCounter, majority_class, uniform_chance};
use ropeline_train::{Accuracy, Card, Progress, RunLimits, StopReason, TrainConfig};

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport, open_store, shard};

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainJob {
    pub model_dir: PathBuf,
    pub train: TrainConfig,
    /// Where shard sets live (default `<store>/_shards`).
    pub shard_dir: Option<PathBuf>,
    /// Train on this snapshot's shards (default: the latest).
    pub snapshot: Option<u64>,
    /// Stop with a checkpoint after this many minutes; the same job later continues.
    pub max_minutes: Option<f64>,
    /// Measure the nearest-neighbour baseline into the card.
    pub baseline: bool,
}

/// The trained model's card and why training stopped.
#[derive(Debug, Clone)]
pub struct Trained {
    pub model_dir: PathBuf,
    pub card: Card,
    pub stop: StopReason,
}

impl JobReport for Trained {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &TrainJob, config: &Config, ctx: &JobContext) -> Result<Trained> {
    let cfg = &job.train;
    let root = config.store.root.as_str();
    let store = open_store(root)?;
    let shards_root = shard::shards_root(root, job.shard_dir.clone())?;
    let shard_cfg = ShardConfig {
        input_size: cfg.model.input_size,
        ..config.shard.shard_config()
    };
    let set = shard::ensure(&store, job.snapshot, &shard_cfg, &shards_root)?.set;
    ctx.say(format!(
        "training `{}` on shard set {} (snapshot {}, {} train / {} val pairs) -> {}",
        cfg.model.name,
        set.id(),
        set.manifest().snapshot,
        set.samples(Split::Train),
        set.samples(Split::Val),
        job.model_dir.display()
    ));

    let started = Instant::now();
    let bar = crate::progress::bar(0, "train");
    let mut on_progress = |p: &Progress| {
        bar.set_length(p.steps_per_epoch);
        bar.set_position(p.step_in_epoch);
        bar.set_message(format!(
            "epoch {}/{} loss pick {:.3} θ {:.3} len {:.3} · {:.0} samples/s · epoch eta {:.0} s",
            p.epoch + 1,
            p.max_epochs,
            p.loss.pick,
            p.loss.theta,
            p.loss.length,
            p.samples_per_s,
            p.epoch_eta_s
        ));
    };
    let limits = RunLimits {
        max_minutes: job.max_minutes,
        ..RunLimits::default()
    };
    let outcome = ropeline_train::train(&set, cfg, &job.model_dir, limits, &mut on_progress)
        .with_context(|| format!("training into {}", job.model_dir.display()))?;
    bar.finish_and_clear();
    let mut card = outcome.card;
    if outcome.stop != StopReason::AlreadyFinished {
        for line in epoch_lines(&card) {
            ctx.say(line);
        }
    }
    match outcome.stop {
        StopReason::TimeLimit => {
            ctx.say(format!(
                "stopped at --max-minutes after {:.1} min with a checkpoint; run the same command to continue",
                started.elapsed().as_secs_f64() / 60.0
            ));
            return Ok(Trained {
                model_dir: job.model_dir.clone(),
                card,
                stop: outcome.stop,
            });
        }
        StopReason::AlreadyFinished => ctx.say(format!("already trained ({}); nothing to do", job.model_dir.display())),
        StopReason::Aborted => bail!("training was aborted"),
        StopReason::EarlyStopping | StopReason::MaxEpochs => {}
    }
    if card.best.is_some() && job.baseline && !card.baselines.contains_key("nearest_neighbour") {
        add_baselines(&store, &set, &mut card)?;
        let dir = ropeline_train::checkpoint::ModelDir::create(&job.model_dir)?;
        dir.save_card(&card)?;
    }
    for line in summary_lines(&card, &job.model_dir) {
        ctx.say(line);
    }
    Ok(Trained {
        model_dir: job.model_dir.clone(),
        card,
        stop: outcome.stop,
    })
}

fn epoch_lines(card: &Card) -> Vec<String> {
    card.epochs
        .iter()
        .map(|e| {
            let offsets = match e.val_offsets_at_centres {
                Some(centres) => format!(
                    ", offsets {:.3} against {centres:.3} at the centres",
                    e.val_loss.offsets
                ),
                None => String::new(),
            };
            let decoded = e.val_decoded.map_or(String::new(), |d| {
                format!(
                    "  pick error {:.2} cells (median {:.2})",
                    d.pick_mean_cells, d.pick_median_cells
                )
            });
            format!(
                "epoch {:>3}  train loss {:.3}  val loss {:.3} (pick {:.3}, θ {:.3}, len {:.3}{offsets})  \
                 pick {:.1}% / ±1 {:.1}%  θ {:.1}% / ±1 {:.1}%  len {:.1}% / ±1 {:.1}%{decoded}  {:.0} samples/s",
                e.epoch + 1,
                e.train_loss.total(),
                e.val_loss.total(),
                e.val_loss.pick,
                e.val_loss.theta,
                e.val_loss.length,
                100.0 * e.val_accuracy.pick_exact,
                100.0 * e.val_accuracy.pick_within_one,
                100.0 * e.val_accuracy.theta_exact,
                100.0 * e.val_accuracy.theta_within_one,
                100.0 * e.val_accuracy.length_exact,
                100.0 * e.val_accuracy.length_within_one,
                e.samples_per_s
            )
        })
        .collect()
}

/// The nearest-neighbour baseline, uniform chance and the majority class on the model's
/// validation pairs, each measured by the same counter as the model.
fn add_baselines(store: &Store, set: &ShardSet, card: &mut Card) -> Result<()> {
    let labels = |split| -> Result<Vec<(String, DiscreteAction)>> {
        set.reader(split, &ReadOptions::default())?
            .map(|s| s.map(|s| (s.transition_id, s.label)).map_err(anyhow::Error::from))
            .collect()
    };
    let (train, val) = (labels(Split::Train)?, labels(Split::Val)?);
    let snap = store.snapshot(ropeline_store::SnapshotId(set.manifest().snapshot))?;
    let index = ropeline_index::build(&snap).context("building the nearest-neighbour baseline's index")?;
    card.baselines.insert(
        "nearest_neighbour".into(),
        nearest_neighbour_accuracy(&index, &train, &val, set.manifest().pick_region)?,
    );
    let val_truth: Vec<DiscreteAction> = val.iter().map(|(_, l)| *l).collect();
    let train_truth: Vec<DiscreteAction> = train.iter().map(|(_, l)| *l).collect();
    card.baselines
        .insert("uniform_chance".into(), uniform_chance(&val_truth));
    card.baselines
        .insert("majority_class".into(), majority_class(&train_truth, &val_truth));
    Ok(())
}

/// For each validation pair, the action of the nearest training pair in thumbnail space, in the
/// classes of the set's pick grid (over `region`).
fn nearest_neighbour_accuracy(
    index: &KnnIndex,
    train: &[(String, DiscreteAction)],
    val: &[(String, DiscreteAction)],
    region: PickRegion,
) -> Result<Accuracy> {
    let position: HashMap<&str, usize> = index
        .entries()
        .iter()
        .enumerate()
        .map(|(i, e)| (e.transition_id.as_str(), i))
        .collect();
    let train_ids: HashSet<&str> = train.iter().map(|(t, _)| t.as_str()).collect();
    let mut queries = Vec::with_capacity(val.len());
    for (t, _) in val {
        let &i = position
            .get(t.as_str())
            .with_context(|| format!("validation transition {t} is not in the snapshot's index"))?;
        queries.push(index.pair(i));
    }
    // Only the training pairs the model saw may answer; k = 8 leaves room to skip filtered-out ones.
    let filter = Filter {
        split: Some(Split::Train),
        ..Filter::default()
    };
    let mut counter = AccuracyCounter::default();
    for (hits, (_, truth)) in index.query_batch(&queries, 8, &filter).iter().zip(val) {
        let Some(n) = hits
            .iter()
            .find(|n| train_ids.contains(index.entries()[n.index].transition_id.as_str()))
        else {
            continue;
        };
        let e = &index.entries()[n.index];
        let action = e.action().context("a recorded action of the index")?;
        let grid = ActionGrid::new(ropeline_schemas::ImageSize::new(e.image_width, e.image_height)).with_region(region);
        counter.add(&grid.encode(&action)?, truth);
    }
    Ok(counter.finish())
}

fn summary_lines(card: &Card, dir: &std::path::Path) -> Vec<String> {
    let Some(best) = &card.best else { return Vec::new() };
    let mut lines = vec![format!(
        "best epoch {} of {} ({:?}); validation accuracy, exact / within one:",
        best.epoch + 1,
        card.epochs.len(),
        card.stop.unwrap_or(StopReason::MaxEpochs)
    )];
    let row = |name: &str, a: &Accuracy| {
        format!(
            "  {name:<18} pick {:>5.1}% / {:>5.1}%   θ {:>5.1}% / {:>5.1}%   length {:>5.1}% / {:>5.1}%",
            100.0 * a.pick_exact,
            100.0 * a.pick_within_one,
            100.0 * a.theta_exact,
            100.0 * a.theta_within_one,
            100.0 * a.length_exact,
            100.0 * a.length_within_one
        )
    };
    lines.push(row("inverse model", &best.val_accuracy));
    for (name, a) in &card.baselines {
        lines.push(row(name, a));
    }
    lines.push(format!("model and card in {}", dir.display()));
    lines
}
