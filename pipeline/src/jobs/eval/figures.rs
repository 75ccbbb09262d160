//! The report's figure inputs that need the model: Fig. 1's pick heat maps, Fig. 2's features,
//! Fig. 5's execution strips.

use std::path::{Path, PathBuf};

use anyhow::Result;
use ropeline_eval::Demonstration;
use ropeline_eval::evaluate;
use ropeline_eval::results::{ExecutionStrip, FeatureSample, PickHeatmap};
use ropeline_schemas::policy::Observation;
use ropeline_schemas::{CameraCalibration, Split};
use ropeline_shard::{ReadOptions, ShardSet};
use ropeline_train::InverseModel;

use super::world::WorldRun;

/// The model's name and what identifies it: its directory and training lineage.
pub fn model_identity(dir: &Path, model: &InverseModel) -> String {
    let card = model.card();
    format!(
        "{} (shards {}, step {})",
        dir.display(),
        card.shards.set_id,
        card.global_step
    )
}

/// Fig. 5: per shape, the first demonstration's first repeat by the first method.
pub(super) fn strips(world: &WorldRun, methods: &[String]) -> Vec<ExecutionStrip> {
    let mut out: Vec<ExecutionStrip> = Vec::new();
    for o in &world.outcomes {
        let demo = &world.demos[o.spec.demo];
        if o.spec.method != 0 || o.spec.repeat != 0 || out.iter().any(|s| s.shape == demo.shape.name()) {
            continue;
        }
        if let Ok(run) = &o.result {
            out.push(evaluate::execution_strip(demo, &methods[0], run, &world.calibration));
        }
    }
    out
}

/// Fig. 1: the model's pick distribution for each shape demonstration's first step.
pub(super) fn heatmaps(
    model: &InverseModel,
    demos: &[Demonstration],
    calibration: &CameraCalibration,
) -> Result<Vec<PickHeatmap>> {
    let mut out = Vec::new();
    for demo in demos.iter().filter(|d| d.seed == 1 && d.images.len() >= 2) {
        let (current, goal) = (&demo.images[0], &demo.images[1]);
        let p = model.predict(
            &Observation::new(demo.image_size, current)?,
            &Observation::new(demo.image_size, goal)?,
        )?;
        out.push(PickHeatmap {
            title: format!("{}: first step", demo.id),
            image_size: demo.image_size,
            image: current.clone(),
            goal: goal.clone(),
            pick_probs: p.pick_probs,
            chosen: evaluate::drawn(&p.action, calibration),
        });
    }
    Ok(out)
}

/// Fig. 2: the model's image features of up to `limit` validation "before" images.
pub(super) fn validation_features(model: &InverseModel, limit: usize) -> Result<Vec<FeatureSample>> {
    let dir = PathBuf::from(&model.card().shards.dir);
    let set = match ShardSet::open(&dir) {
        Ok(set) => set,
        Err(e) => {
            eprintln!(
                "warning: no t-SNE figure: the model's shard set {} cannot be read ({e})",
                dir.display()
            );
            return Ok(Vec::new());
        }
    };
    let side = set.input_size();
    let size = ropeline_schemas::ImageSize::new(side, side);
    let mut samples = Vec::new();
    for sample in set.reader(Split::Val, &ReadOptions::default())?.take(limit) {
        samples.push(sample?);
    }
    let observations = samples
        .iter()
        .map(|s| Observation::new(size, &s.before))
        .collect::<Result<Vec<_>, _>>()?;
    let features = model.features(&observations)?;
    Ok(samples
        .iter()
        .zip(features)
        .map(|(s, features)| FeatureSample {
            label: s.transition_id.clone(),
            features,
            thumbnail: ropeline_vision::resize_rgb(&s.before, size, 32),
        })
        .collect())
}
