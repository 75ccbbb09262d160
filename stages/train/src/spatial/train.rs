//! Training the spatial model from shards: batches of prepared pairs, Adam, validation after
//! every epoch (losses and the decoded error against the recorded actions), early stopping, a
//! resumable checkpoint and a time limit. The same shards as the paper's model (any input size:
//! the spatial model wants 96), so both families train and validate on the same pairs.
//!
//! ```text
//! <model dir>/spatial.safetensors               best weights (lowest validation loss)
//! <model dir>/spatial_card.json                 the training card: configuration, lineage, epochs
//! <model dir>/spatial_checkpoint/state.json     where training is; names the checkpoint file
//! <model dir>/spatial_checkpoint/step-<n>.safetensors  weights and Adam's moments at step n
//! ```
//!
//! `state.json` is replaced after its checkpoint file is whole, so a kill leaves either the old or
//! the new checkpoint. The order of every epoch's samples and each pair's shift are functions of
//! (seed, epoch, position), so a resumed run sees the batches an uninterrupted one would have.

use std::f64::consts::TAU;
use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::{ImageSize, Split};
use ropeline_shard::{ReadOptions, ShardSet};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour};
use serde::{Deserialize, Serialize};

use super::augment::random_shift;
use super::labels::action_of_label;
use super::pairs::{Pair, PairCounts, PairRules, prepare};
use super::params::Adam;
use super::weights::{load_checkpoint, save_checkpoint, save_weights};
use super::{SpatialConfig, SpatialError, SpatialLosses, SpatialNet};
use crate::card::ShardLineage;
use crate::config::StopReason;
use crate::train::RunLimits;

/// Everything that decides what a spatial training run computes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpatialTrainConfig {
    pub model: SpatialConfig,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_epochs: u32,
    /// Stop after this many epochs without a lower validation loss.
    pub patience: u32,
    pub seed: u64,
    pub checkpoint_every_steps: u64,
    /// Largest shift of the augmentation along each axis, input pixels; 0 turns it off.
    pub max_shift_px: i32,
    /// How the pick mask tells rope from table in the current image.
    pub segment: SegmentConfig,
    /// A pair whose images differ in fewer pixels is one where nothing moved: dropped, counted.
    pub min_changed_pixels: usize,
    /// Validation pairs measured after each epoch, the first of the split's stored order; 0: all.
    pub val_pairs: usize,
}

impl Default for SpatialTrainConfig {
    fn default() -> Self {
        Self {
            model: SpatialConfig::standard(),
            learning_rate: 1e-3,
            batch_size: 16,
            max_epochs: 10,
            patience: 3,
            seed: 0,
            checkpoint_every_steps: 200,
            max_shift_px: 4,
            segment: SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
            min_changed_pixels: 4,
            val_pairs: 2000,
        }
    }
}

/// How far the decoded actions lie from the recorded ones (the recorded action itself, not its
/// classes), in the input image's pixels, degrees and millimetres.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SpatialDecodedError {
    pub samples: u64,
    pub pick_mean_px: f64,
    pub pick_median_px: f64,
    /// The pick's error as a fraction of the image side (× the camera's width: camera pixels).
    pub pick_mean_image_fraction: f64,
    pub theta_mean_deg: f64,
    pub length_mean_mm: f64,
}

/// One finished epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialEpoch {
    pub epoch: u32,
    pub train_loss: SpatialLosses,
    pub val_loss: SpatialLosses,
    pub val_error: SpatialDecodedError,
    pub seconds: f64,
    pub samples_per_s: f64,
}

/// Where a run is; the card is this plus the model's lineage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialState {
    pub family: String,
    pub config: SpatialTrainConfig,
    pub shards: ShardLineage,
    pub epoch: u32,
    pub step_in_epoch: u64,
    pub global_step: u64,
    /// Sums of this epoch's batch-mean losses, and the batches summed.
    pub epoch_loss_sum: SpatialLosses,
    pub epoch_batches: u64,
    pub history: Vec<SpatialEpoch>,
    pub best: Option<SpatialEpoch>,
    pub epochs_since_best: u32,
    pub finished: Option<StopReason>,
    pub train_pairs: PairCounts,
    pub val_pairs: PairCounts,
    /// The checkpoint file holding this state's tensors, inside the checkpoint folder.
    pub checkpoint: String,
}

/// Where a run is, for a progress bar.
#[derive(Debug, Clone)]
pub struct SpatialProgress {
    pub epoch: u32,
    pub max_epochs: u32,
    pub step_in_epoch: u64,
    pub steps_per_epoch: u64,
    pub global_step: u64,
    pub loss: SpatialLosses,
    pub samples_per_s: f64,
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct SpatialOutcome {
    pub stop: StopReason,
    pub state: SpatialState,
    pub resumed: bool,
}

/// The family's name in cards and reports.
pub const FAMILY: &str = "spatial";
pub const WEIGHTS_FILE: &str = "spatial.safetensors";
pub const CARD_FILE: &str = "spatial_card.json";
const CHECKPOINT_DIR: &str = "spatial_checkpoint";
const STATE_FILE: &str = "state.json";

fn file_error(path: &Path, e: impl std::fmt::Display) -> SpatialError {
    SpatialError::File {
        path: path.to_path_buf(),
        problem: e.to_string(),
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), SpatialError> {
    let text = serde_json::to_vec_pretty(value).map_err(|e| file_error(path, e))?;
    ropeline_store::fsutil::write_atomic(path, &text).map_err(|e| file_error(path, e))
}

/// The state of a run in `model_dir`, if one was started there.
pub fn load_state(model_dir: &Path) -> Result<Option<SpatialState>, SpatialError> {
    let path = model_dir.join(CHECKPOINT_DIR).join(STATE_FILE);
    match std::fs::read(&path) {
        Ok(bytes) => serde_json::from_slice(&bytes)
            .map(Some)
            .map_err(|e| file_error(&path, format!("{e}; remove the folder to start over"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(file_error(&path, e)),
    }
}

/// The training card of a finished or stopped run in `model_dir`.
pub fn load_card(model_dir: &Path) -> Result<SpatialState, SpatialError> {
    let path = model_dir.join(CARD_FILE);
    let bytes = std::fs::read(&path).map_err(|e| file_error(&path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| file_error(&path, e))
}

fn save_progress(
    model_dir: &Path,
    net: &SpatialNet,
    adam: &Adam,
    state: &mut SpatialState,
) -> Result<(), SpatialError> {
    let dir = model_dir.join(CHECKPOINT_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| file_error(&dir, e))?;
    let old = std::mem::take(&mut state.checkpoint);
    state.checkpoint = format!("step-{}.safetensors", state.global_step);
    save_checkpoint(net, adam, &dir.join(&state.checkpoint))?;
    write_json(&dir.join(STATE_FILE), state)?;
    write_json(&model_dir.join(CARD_FILE), state)?;
    if !old.is_empty() && old != state.checkpoint {
        // The state no longer names it; a failure to remove leaves a stale file, nothing worse.
        let _ = std::fs::remove_file(dir.join(old));
    }
    Ok(())
}

fn epoch_seed(seed: u64, epoch: u32) -> u64 {
    seed ^ (u64::from(epoch) + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Trains (or resumes training) the spatial model on `set` into `model_dir`.
pub fn train_spatial(
    set: &ShardSet,
    cfg: &SpatialTrainConfig,
    model_dir: &Path,
    limits: RunLimits,
    on_progress: &mut dyn FnMut(&SpatialProgress),
) -> Result<SpatialOutcome, SpatialError> {
    if set.input_size() != cfg.model.input_size {
        return Err(SpatialError::Config(format!(
            "the shard set {} holds {}×{} images but the spatial model takes {}×{}: build shards with input_size {}",
            set.id(),
            set.input_size(),
            set.input_size(),
            cfg.model.input_size,
            cfg.model.input_size,
            cfg.model.input_size
        )));
    }
    if cfg.batch_size == 0 {
        return Err(SpatialError::Config("batch_size must be at least 1".into()));
    }
    std::fs::create_dir_all(model_dir).map_err(|e| file_error(model_dir, e))?;
    let lineage = ShardLineage::of(set);
    let (mut net, mut adam, mut state, resumed) = match load_state(model_dir)? {
        Some(state) => {
            if state.config != *cfg || state.shards.set_id != lineage.set_id {
                return Err(SpatialError::Config(format!(
                    "{} holds a spatial run with another configuration or shard set ({}); use another --model-dir or remove it",
                    model_dir.display(),
                    state.shards.set_id
                )));
            }
            let path = model_dir.join(CHECKPOINT_DIR).join(&state.checkpoint);
            let (net, adam) = load_checkpoint(&path, cfg.learning_rate)?;
            (net, adam, state, true)
        }
        None => {
            let net = SpatialNet::new(cfg.model.clone(), cfg.seed)?;
            let adam = Adam::new(&net.params, cfg.learning_rate);
            let state = SpatialState {
                family: FAMILY.into(),
                config: cfg.clone(),
                shards: lineage,
                epoch: 0,
                step_in_epoch: 0,
                global_step: 0,
                epoch_loss_sum: SpatialLosses::default(),
                epoch_batches: 0,
                history: Vec::new(),
                best: None,
                epochs_since_best: 0,
                finished: None,
                train_pairs: PairCounts::default(),
                val_pairs: PairCounts::default(),
                checkpoint: String::new(),
            };
            (net, adam, state, false)
        }
    };
    if let Some(stop) = state.finished {
        return Ok(SpatialOutcome {
            stop: if stop == StopReason::AlreadyFinished {
                stop
            } else {
                StopReason::AlreadyFinished
            },
            state,
            resumed,
        });
    }
    let rules = PairRules {
        model: &cfg.model,
        region: set.manifest().pick_region,
        segment: &cfg.segment,
        min_changed_pixels: cfg.min_changed_pixels,
    };
    let started = Instant::now();
    let steps_per_epoch = set.samples(Split::Train).div_ceil(cfg.batch_size as u64);
    let mut steps_this_run = 0u64;
    while state.epoch < cfg.max_epochs {
        let epoch_started = Instant::now();
        let mut seen = 0u64;
        let reader = set.reader(
            Split::Train,
            &ReadOptions {
                epoch_shuffle: Some(epoch_seed(cfg.seed, state.epoch)),
                ..ReadOptions::default()
            },
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(epoch_seed(cfg.seed ^ 0x5417, state.epoch));
        let mut batch: Vec<Pair> = Vec::with_capacity(cfg.batch_size);
        let mut batches_done = 0u64;
        // Every epoch's pair counts are taken afresh; the batches a resumed epoch skips are
        // prepared again, so a resumed epoch counts as a whole one.
        let mut counts = PairCounts::default();
        let mut samples = reader.peekable();
        loop {
            let next = samples.next().transpose()?;
            let end = next.is_none();
            if let Some(sample) = next {
                let shift = (cfg.max_shift_px > 0).then(|| random_shift(&mut rng, cfg.max_shift_px));
                if let Some(pair) = prepare(sample, &rules, shift, &mut counts) {
                    batch.push(pair);
                }
            }
            let full = batch.len() >= cfg.batch_size;
            let last = end && !batch.is_empty();
            if !(full || last) {
                if end {
                    break;
                }
                continue;
            }
            batches_done += 1;
            if batches_done <= state.step_in_epoch {
                batch.clear();
                continue;
            }
            let inputs: Vec<_> = batch.iter().map(Pair::input).collect();
            let labels: Vec<_> = batch.iter().map(|p| p.label).collect();
            let (losses, grads) = net.loss_and_gradients(&inputs, &labels)?;
            adam.update(&mut net.params, grads);
            seen += batch.len() as u64;
            batch.clear();
            state.step_in_epoch += 1;
            state.global_step += 1;
            state.epoch_batches += 1;
            add_losses(&mut state.epoch_loss_sum, &losses);
            steps_this_run += 1;
            on_progress(&SpatialProgress {
                epoch: state.epoch,
                max_epochs: cfg.max_epochs,
                step_in_epoch: state.step_in_epoch,
                steps_per_epoch,
                global_step: state.global_step,
                loss: mean_losses(&state.epoch_loss_sum, state.epoch_batches),
                samples_per_s: seen as f64 / epoch_started.elapsed().as_secs_f64().max(1e-9),
            });
            if limits.abort_after_steps.is_some_and(|n| steps_this_run >= n) {
                return Ok(SpatialOutcome {
                    stop: StopReason::Aborted,
                    state,
                    resumed,
                });
            }
            if limits
                .max_minutes
                .is_some_and(|m| started.elapsed().as_secs_f64() >= m * 60.0)
            {
                save_progress(model_dir, &net, &adam, &mut state)?;
                return Ok(SpatialOutcome {
                    stop: StopReason::TimeLimit,
                    state,
                    resumed,
                });
            }
            if state.global_step.is_multiple_of(cfg.checkpoint_every_steps.max(1)) {
                save_progress(model_dir, &net, &adam, &mut state)?;
            }
            if end {
                break;
            }
        }
        state.train_pairs = counts;
        let (val_loss, val_error, val_counts) = validate(&net, set, &rules, cfg.val_pairs, cfg.batch_size)?;
        state.val_pairs = val_counts;
        let record = SpatialEpoch {
            epoch: state.epoch,
            train_loss: mean_losses(&state.epoch_loss_sum, state.epoch_batches),
            val_loss,
            val_error,
            seconds: epoch_started.elapsed().as_secs_f64(),
            samples_per_s: seen as f64 / epoch_started.elapsed().as_secs_f64().max(1e-9),
        };
        let better = state
            .best
            .as_ref()
            .is_none_or(|b| val_loss.total() < b.val_loss.total());
        if better {
            save_weights(&net, &model_dir.join(WEIGHTS_FILE))?;
            state.best = Some(record.clone());
            state.epochs_since_best = 0;
        } else {
            state.epochs_since_best += 1;
        }
        state.history.push(record);
        state.epoch += 1;
        state.step_in_epoch = 0;
        state.epoch_loss_sum = SpatialLosses::default();
        state.epoch_batches = 0;
        if state.epochs_since_best >= cfg.patience {
            state.finished = Some(StopReason::EarlyStopping);
        } else if state.epoch >= cfg.max_epochs {
            state.finished = Some(StopReason::MaxEpochs);
        }
        save_progress(model_dir, &net, &adam, &mut state)?;
        if let Some(stop) = state.finished {
            return Ok(SpatialOutcome { stop, state, resumed });
        }
    }
    state.finished = Some(StopReason::MaxEpochs);
    save_progress(model_dir, &net, &adam, &mut state)?;
    Ok(SpatialOutcome {
        stop: StopReason::MaxEpochs,
        state,
        resumed,
    })
}

fn add_losses(sum: &mut SpatialLosses, l: &SpatialLosses) {
    sum.pick += l.pick;
    sum.theta += l.theta;
    sum.length += l.length;
}

fn mean_losses(sum: &SpatialLosses, n: u64) -> SpatialLosses {
    let n = n.max(1) as f64;
    SpatialLosses {
        pick: sum.pick / n,
        theta: sum.theta / n,
        length: sum.length / n,
    }
}

/// The validation loss and decoded error over the first `limit` validation pairs (0: all), in
/// the split's stored order, unshifted.
pub fn validate(
    net: &SpatialNet,
    set: &ShardSet,
    rules: &PairRules<'_>,
    limit: usize,
    batch_size: usize,
) -> Result<(SpatialLosses, SpatialDecodedError, PairCounts), SpatialError> {
    let reader = set.reader(Split::Val, &ReadOptions::default())?;
    let mut counts = PairCounts::default();
    let mut sum = SpatialLosses::default();
    let mut batches = 0u64;
    let mut errors = ErrorSums::default();
    let mut batch: Vec<Pair> = Vec::new();
    let mut taken = 0usize;
    let mut samples = reader;
    loop {
        let next = if limit == 0 || taken < limit {
            samples.next().transpose()?
        } else {
            None
        };
        let end = next.is_none();
        if let Some(pair) = next.and_then(|s| prepare(s, rules, None, &mut counts)) {
            batch.push(pair);
            taken += 1;
        }
        if batch.len() < batch_size && !end {
            continue;
        }
        if !batch.is_empty() {
            let inputs: Vec<_> = batch.iter().map(Pair::input).collect();
            let labels: Vec<_> = batch.iter().map(|p| p.label).collect();
            let (losses, _) = net.loss_and_gradients(&inputs, &labels)?;
            add_losses(&mut sum, &losses);
            batches += 1;
            for (pair, predicted) in batch.iter().zip(net.predict(&inputs)?) {
                errors.add(pair, &predicted.label, &net.config);
            }
            batch.clear();
        }
        if end {
            break;
        }
    }
    Ok((mean_losses(&sum, batches), errors.finish(&net.config), counts))
}

#[derive(Default)]
struct ErrorSums {
    pick: Vec<f64>,
    theta_deg: f64,
    length_mm: f64,
}

impl ErrorSums {
    fn add(&mut self, pair: &Pair, predicted: &super::SpatialLabel, cfg: &SpatialConfig) {
        let image = ImageSize::new(cfg.input_size, cfg.input_size);
        let Ok(action) = action_of_label(predicted, image, cfg) else {
            return;
        };
        let (p, t) = (action.pick(), pair.action.pick());
        self.pick.push((p.x - t.x).hypot(p.y - t.y));
        let d = (action.theta() - pair.action.theta()).rem_euclid(TAU);
        self.theta_deg += d.min(TAU - d).to_degrees();
        self.length_mm += (action.length_m() - pair.action.length_m()).abs() * 1e3;
    }

    fn finish(&self, cfg: &SpatialConfig) -> SpatialDecodedError {
        let n = self.pick.len();
        if n == 0 {
            return SpatialDecodedError::default();
        }
        let mut sorted = self.pick.clone();
        sorted.sort_by(f64::total_cmp);
        let mean = self.pick.iter().sum::<f64>() / n as f64;
        SpatialDecodedError {
            samples: n as u64,
            pick_mean_px: mean,
            pick_median_px: sorted[n / 2],
            pick_mean_image_fraction: mean / f64::from(cfg.input_size),
            theta_mean_deg: self.theta_deg / n as f64,
            length_mean_mm: self.length_mm / n as f64,
        }
    }
}
