//! `summary.json`: what a finished round produced, with both models' validation on the same pairs.

use std::path::Path;

use anyhow::{Context, Result};
use ropeline_active::GoalProgress;
use ropeline_schemas::policy::Observation as ModelObservation;
use ropeline_schemas::{ImageSize, Split};
use ropeline_shard::{ReadOptions, ShardSet};
use ropeline_train::{Accuracy, AccuracyCounter, InverseModel};
use serde::{Deserialize, Serialize};

use super::options::TrainMode;
use super::state::{Collected, Ingested, RoundState, Sharded, Trained};

/// Validation accuracy of the parent and the new model on the same pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub pairs: u64,
    pub parent: Option<Accuracy>,
    pub model: Option<Accuracy>,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Summary {
    pub round: u32,
    pub parent_model: ModelRef,
    pub model: ModelRef,
    pub snapshot_in: u64,
    pub snapshot_out: u64,
    pub shard_set: Sharded,
    pub goal_buffer: String,
    pub train_mode: TrainMode,
    pub actions: u64,
    pub resets: u64,
    pub failed_actions: u64,
    pub dropped_actions: u64,
    pub predicted_actions: u64,
    pub random_fallbacks: u64,
    /// Per goal: thumbnail distance (32×32, mean absolute difference, 0–255) before and after.
    pub goals: Vec<GoalProgress>,
    pub validation: Comparison,
    pub log_files: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelRef {
    pub id: String,
    pub dir: String,
}

pub fn summarise(
    state: &RoundState,
    collected: Collected,
    ingested: Ingested,
    sharded: Sharded,
    trained: Trained,
) -> Result<Summary> {
    let plan = &state.plan;
    let set =
        ShardSet::open(Path::new(&sharded.dir)).with_context(|| format!("opening the shard set {}", sharded.dir))?;
    let parent = InverseModel::load(Path::new(&plan.parent_model_dir))?;
    let model = InverseModel::load(Path::new(&trained.model_dir))?;
    let (pairs, parent_acc) = val_accuracy(&parent, &set)?;
    let (_, model_acc) = val_accuracy(&model, &set)?;
    Ok(Summary {
        round: plan.round,
        parent_model: ModelRef {
            id: plan.parent_model_id.clone(),
            dir: plan.parent_model_dir.clone(),
        },
        model: ModelRef {
            id: trained.model_id,
            dir: trained.model_dir,
        },
        snapshot_in: plan.snapshot_in,
        snapshot_out: ingested.snapshot_out,
        shard_set: sharded,
        goal_buffer: plan.goal_buffer_id.clone(),
        train_mode: plan.options.train.mode,
        actions: collected.actions,
        resets: collected.resets,
        failed_actions: collected.failed_actions,
        dropped_actions: collected.dropped_actions,
        predicted_actions: collected.policy.predicted,
        random_fallbacks: collected.policy.fallbacks,
        goals: collected.policy.goals,
        validation: Comparison {
            pairs,
            parent: parent_acc,
            model: model_acc,
        },
        log_files: collected.files,
    })
}

/// A model's accuracy on the validation pairs of `set` (`None` without any).
fn val_accuracy(model: &InverseModel, set: &ShardSet) -> Result<(u64, Option<Accuracy>)> {
    let side = set.manifest().input_size;
    let size = ImageSize::new(side, side);
    let mut counter = AccuracyCounter::default();
    let mut pairs = 0u64;
    let mut batch = Vec::new();
    let mut reader = set.reader(Split::Val, &ReadOptions::default())?.peekable();
    while reader.peek().is_some() {
        batch.clear();
        for s in reader.by_ref().take(64) {
            batch.push(s?);
        }
        let obs = batch
            .iter()
            .map(|s| {
                Ok((
                    ModelObservation::new(size, &s.before)?,
                    ModelObservation::new(size, &s.after)?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        for (p, s) in model.predict_batch(&obs)?.iter().zip(&batch) {
            counter.add(&p.discrete, &s.label);
            pairs += 1;
        }
    }
    Ok((pairs, (pairs > 0).then(|| counter.finish())))
}

/// The round's summary for a person, line by line.
pub fn lines(s: &Summary, summary_file: &Path) -> Vec<String> {
    let mut out = Vec::new();
    out.push(format!(
        "round {}: {} actions ({} predicted, {} random fallbacks, {} failed), {} resets, toward {} goals of buffer {}",
        s.round,
        s.actions,
        s.predicted_actions,
        s.random_fallbacks,
        s.failed_actions,
        s.resets,
        s.goals.len(),
        s.goal_buffer
    ));
    out.push(format!(
        "  store snapshot {} -> {}, shard set {} ({} train / {} val pairs), model {} {} from parent {}",
        s.snapshot_in,
        s.snapshot_out,
        s.shard_set.set_id,
        s.shard_set.train_samples,
        s.shard_set.val_samples,
        s.model.id,
        match s.train_mode {
            TrainMode::FineTune => "fine-tuned",
            TrainMode::Retrain => "retrained",
        },
        s.parent_model.id
    ));
    let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
    out.push("  goal  shape     actions  thumbnail distance before -> after (best)".to_owned());
    for g in s.goals.iter().filter(|g| g.actions > 0) {
        out.push(format!(
            "  {:>4}  {:<8}  {:>7}  {} -> {} ({})",
            g.goal,
            g.label,
            g.actions,
            f(g.mean_before),
            f(g.mean_after),
            f(g.best_after)
        ));
    }
    let acc = |a: &Option<Accuracy>| {
        a.as_ref().map_or_else(
            || "-".to_string(),
            |a| {
                format!(
                    "pick {:.1}%  θ {:.1}%  length {:.1}%",
                    100.0 * a.pick_exact,
                    100.0 * a.theta_exact,
                    100.0 * a.length_exact
                )
            },
        )
    };
    out.push(format!(
        "  validation on the same {} pairs (exact):",
        s.validation.pairs
    ));
    out.push(format!("    parent {}", acc(&s.validation.parent)));
    out.push(format!("    new    {}", acc(&s.validation.model)));
    out.push(format!("round {} finished: {}", s.round, summary_file.display()));
    out
}
