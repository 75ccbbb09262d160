//! `ropeline train`: shards of the latest snapshot (built if missing), the inverse model trained
//! on them with a progress bar, and the training card with the baselines on the same validation
//! pairs. `ropeline predict` asks a trained model for the action between two images.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use ropeline_index::{Filter, KnnIndex};
use ropeline_schemas::policy::Observation;
use ropeline_schemas::{ActionGrid, DiscreteAction, Split};
use ropeline_shard::{ReadOptions, ShardConfig, ShardSet};
use ropeline_store::Store;
use ropeline_train::metrics::{AccuracyCounter, majority_class, uniform_chance};
use ropeline_train::model::ModelConfig;
use ropeline_train::{Accuracy, Card, InverseModel, Progress, RunLimits, StopReason, TrainConfig};
use serde::{Deserialize, Serialize};

use crate::Outcome;
use crate::config::Config;

/// `[train]`: the inverse model and how it is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSection {
    /// Where `ropeline train` writes the model, its card and its checkpoints.
    pub model_dir: String,
    /// Stream preset: `cpu` (64×64 input, sized for a small CPU) or `paper` (AlexNet-like, 227×227).
    pub model: String,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_epochs: u32,
    /// Early stopping: epochs without a lower validation loss before training stops.
    pub patience: u32,
    pub seed: u64,
    pub checkpoint_every_steps: u64,
    /// Steps the streams stay frozen when they start from `--init-weights` (the paper: 5000).
    pub freeze_stream_steps: u64,
}

impl Default for TrainSection {
    fn default() -> Self {
        let t = TrainConfig::default();
        Self {
            model_dir: "data/generated/model".into(),
            model: t.model.name.clone(),
            learning_rate: t.learning_rate,
            batch_size: t.batch_size,
            max_epochs: t.max_epochs,
            patience: t.patience,
            seed: t.seed,
            checkpoint_every_steps: t.checkpoint_every_steps,
            freeze_stream_steps: 5000,
        }
    }
}

/// The training knobs a command may override (unset: `[train]`'s value), shared by `train` and
/// `active-round`.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, serde::Serialize, serde::Deserialize)]
pub struct TrainKnobs {
    /// Stream preset, `cpu` or `paper` (`active-round --train-mode fine-tune` keeps the parent's).
    #[arg(long)]
    pub model: Option<String>,
    #[arg(long)]
    pub learning_rate: Option<f64>,
    #[arg(long)]
    pub batch_size: Option<usize>,
    #[arg(long)]
    pub max_epochs: Option<u32>,
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Model directory (default `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    #[command(flatten)]
    pub knobs: TrainKnobs,
    #[arg(long)]
    pub patience: Option<u32>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop with a checkpoint after this many minutes; the same command later continues.
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Start the streams from these weights (safetensors with our parameter names), frozen for
    /// `[train] freeze_stream_steps` steps, as the paper did with ImageNet weights.
    #[arg(long)]
    pub init_weights: Option<PathBuf>,
    /// Where shard sets live (default `<store root>/_shards`).
    #[arg(long)]
    pub shard_dir: Option<PathBuf>,
    /// Skip the nearest-neighbour baseline in the card.
    #[arg(long)]
    pub no_baseline: bool,
    /// Train on this snapshot's shards (default: the latest snapshot).
    #[arg(long)]
    pub snapshot: Option<u64>,
}

#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// Model directory (default `[train] model_dir`).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The image now (PNG).
    #[arg(long)]
    pub current: PathBuf,
    /// The image wanted next (PNG).
    #[arg(long)]
    pub goal: PathBuf,
}

pub fn run_train(args: TrainArgs, config: &Config) -> Result<Outcome> {
    let section = &config.train;
    let model_dir = args
        .model_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&section.model_dir));
    let cfg = train_config(&args, section)?;
    let root = config.store.root.as_str();
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    let shards_root = crate::cmd::shard::shards_root(root, args.shard_dir.clone())?;
    let shard_cfg = ShardConfig {
        input_size: cfg.model.input_size,
        ..crate::cmd::shard::shard_config(config)
    };
    let set = crate::cmd::shard::ensure_shards_at(&store, args.snapshot, &shard_cfg, &shards_root)?.set;
    println!(
        "training `{}` on shard set {} (snapshot {}, {} train / {} val pairs) -> {}",
        cfg.model.name,
        set.id(),
        set.manifest().snapshot,
        set.samples(Split::Train),
        set.samples(Split::Val),
        model_dir.display()
    );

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
        max_minutes: args.max_minutes,
        ..RunLimits::default()
    };
    let outcome = ropeline_train::train(&set, &cfg, &model_dir, limits, &mut on_progress)
        .with_context(|| format!("training into {}", model_dir.display()))?;
    bar.finish_and_clear();
    let mut card = outcome.card;
    if outcome.stop != StopReason::AlreadyFinished {
        for e in &card.epochs {
            println!(
                "epoch {:>3}  train loss {:.3}  val loss {:.3} (pick {:.3}, θ {:.3}, len {:.3})  \
                 pick {:.1}% / ±1 {:.1}%  θ {:.1}% / ±1 {:.1}%  len {:.1}% / ±1 {:.1}%  {:.0} samples/s",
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
            );
        }
    }
    match outcome.stop {
        StopReason::TimeLimit => {
            println!(
                "stopped at --max-minutes after {:.1} min with a checkpoint; run the same command to continue",
                started.elapsed().as_secs_f64() / 60.0
            );
            return Ok(Outcome::Success);
        }
        StopReason::AlreadyFinished => println!("already trained ({}); nothing to do", model_dir.display()),
        StopReason::Aborted => bail!("training was aborted"),
        StopReason::EarlyStopping | StopReason::MaxEpochs => {}
    }
    if card.best.is_some() && !args.no_baseline && !card.baselines.contains_key("nearest_neighbour") {
        add_baselines(&store, &set, &mut card)?;
        let dir = ropeline_train::checkpoint::ModelDir::create(&model_dir)?;
        dir.save_card(&card)?;
    }
    print_summary(&card, &model_dir);
    Ok(Outcome::Success)
}

fn train_config(args: &TrainArgs, section: &TrainSection) -> Result<TrainConfig> {
    let preset = args.knobs.model.as_deref().unwrap_or(&section.model);
    let model =
        ModelConfig::preset(preset).with_context(|| format!("unknown model preset `{preset}`; use cpu or paper"))?;
    Ok(TrainConfig {
        model,
        learning_rate: args.knobs.learning_rate.unwrap_or(section.learning_rate),
        batch_size: args.knobs.batch_size.unwrap_or(section.batch_size),
        max_epochs: args.knobs.max_epochs.unwrap_or(section.max_epochs),
        patience: args.patience.unwrap_or(section.patience),
        seed: args.seed.unwrap_or(section.seed),
        checkpoint_every_steps: section.checkpoint_every_steps,
        freeze_stream_steps: if args.init_weights.is_some() {
            section.freeze_stream_steps
        } else {
            0
        },
        init_weights: args.init_weights.clone(),
    })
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
        nearest_neighbour_accuracy(&index, &train, &val)?,
    );
    let val_truth: Vec<DiscreteAction> = val.iter().map(|(_, l)| *l).collect();
    let train_truth: Vec<DiscreteAction> = train.iter().map(|(_, l)| *l).collect();
    card.baselines
        .insert("uniform_chance".into(), uniform_chance(&val_truth));
    card.baselines
        .insert("majority_class".into(), majority_class(&train_truth, &val_truth));
    Ok(())
}

/// For each validation pair, the action of the nearest training pair in thumbnail space.
fn nearest_neighbour_accuracy(
    index: &KnnIndex,
    train: &[(String, DiscreteAction)],
    val: &[(String, DiscreteAction)],
) -> Result<Accuracy> {
    use std::collections::{HashMap, HashSet};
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
        let grid = ActionGrid::new(ropeline_schemas::ImageSize::new(e.image_width, e.image_height));
        counter.add(&grid.encode(&action)?, truth);
    }
    Ok(counter.finish())
}

fn print_summary(card: &Card, dir: &Path) {
    let Some(best) = &card.best else { return };
    println!(
        "best epoch {} of {} ({:?}); validation accuracy, exact / within one:",
        best.epoch + 1,
        card.epochs.len(),
        card.stop.unwrap_or(StopReason::MaxEpochs)
    );
    let row = |name: &str, a: &Accuracy| {
        println!(
            "  {name:<18} pick {:>5.1}% / {:>5.1}%   θ {:>5.1}% / {:>5.1}%   length {:>5.1}% / {:>5.1}%",
            100.0 * a.pick_exact,
            100.0 * a.pick_within_one,
            100.0 * a.theta_exact,
            100.0 * a.theta_within_one,
            100.0 * a.length_exact,
            100.0 * a.length_within_one
        )
    };
    row("inverse model", &best.val_accuracy);
    for (name, a) in &card.baselines {
        row(name, a);
    }
    println!("model and card in {}", dir.display());
}

pub fn run_predict(args: PredictArgs, config: &Config) -> Result<Outcome> {
    let dir = args.model.unwrap_or_else(|| PathBuf::from(&config.train.model_dir));
    let model = InverseModel::load(&dir).with_context(|| format!("loading the model in {}", dir.display()))?;
    let (cs, current) = crate::cmd::read_png_rgb(&args.current)?;
    let (gs, goal) = crate::cmd::read_png_rgb(&args.goal)?;
    let p = model.predict(&Observation::new(cs, &current)?, &Observation::new(gs, &goal)?)?;
    let a = p.action;
    let top = |probs: &[f32]| probs.iter().cloned().fold(0.0f32, f32::max);
    println!(
        "pick ({:.1}, {:.1}) px [cell {} p={:.2}]  theta {:.3} rad [bin {} p={:.2}]  length {:.3} m [bin {} p={:.2}]",
        a.pick().x,
        a.pick().y,
        p.discrete.pick.index(),
        top(&p.pick_probs),
        a.theta(),
        p.discrete.theta.index(),
        top(&p.theta_probs),
        a.length_m(),
        p.discrete.length.index(),
        top(&p.length_probs)
    );
    Ok(Outcome::Success)
}
