//! The training loop: batches from shards, Adam, validation after every epoch, early stopping,
//! checkpoints that a killed run resumes from, and a time limit for scheduled jobs.
//!
//! Reproducibility: the weights are initialised from the seed, the order of every epoch's samples
//! is a function of (seed, epoch), and the checkpoint records how far into its epoch the run got, so
//! a resumed run replays exactly the batches an uninterrupted one would have seen.

use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::nn::loss::CrossEntropyLossConfig;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor, TensorData};
use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, THETA_BINS};
use ropeline_schemas::{BinOffsets, DiscreteAction, LengthBin, PickClass, Split, ThetaBin};
use ropeline_shard::{ReadOptions, Sample, ShardSet};

use crate::card::{Card, EpochRecord, HeadLosses, LossMeans, ShardLineage};
use crate::checkpoint::{self, ModelDir, TrainState};
use crate::input::{images_to_tensor, labels_to_tensor, to_rows};
use crate::metrics::{Accuracy, AccuracyCounter, DecodedError, DecodedErrorCounter};
use crate::model::{InverseNet, TeacherLabels};
use crate::{Result, TrainError};

/// The run's configuration, kept reachable where it used to be defined (`ropeline_train::train::TrainConfig`).
pub use crate::config::{StopReason, TrainConfig};

/// Limits of one invocation, which a resumed run does not inherit.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunLimits {
    /// Stop (with a checkpoint) once this much wall time has passed.
    pub max_minutes: Option<f64>,
    /// Stop after this many optimiser steps in this invocation, without a final checkpoint, as if
    /// the process had been killed there (the tests of resumption use it).
    pub abort_after_steps: Option<u64>,
}

/// Where a run is, for a progress bar.
#[derive(Debug, Clone)]
pub struct Progress {
    pub epoch: u32,
    pub max_epochs: u32,
    pub step_in_epoch: u64,
    pub steps_per_epoch: u64,
    pub global_step: u64,
    /// Running mean of this epoch's training losses.
    pub loss: HeadLosses,
    pub samples_per_s: f64,
    /// Seconds to the end of this epoch at the current rate.
    pub epoch_eta_s: f64,
}

#[derive(Debug, Clone)]
pub struct TrainOutcome {
    pub stop: StopReason,
    pub card: Card,
    /// Whether this invocation resumed from a checkpoint.
    pub resumed: bool,
}

/// Trains (or resumes training) into `model_dir` from the shard set. The model's pick classes are
/// the set's (its manifest's `pick_region`, whatever `cfg.model.pick_region` says), and its card
/// records them.
///
/// The initial weights come from the backend's RNG, seeded with `cfg.seed`, which is one for the
/// whole process: two trainings started at the same moment in one process (not two processes)
/// draw from it in turn, and neither then starts from its seed's weights.
pub fn train(
    set: &ShardSet,
    cfg: &TrainConfig,
    model_dir: &Path,
    limits: RunLimits,
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<TrainOutcome> {
    let cfg = &TrainConfig {
        model: crate::ModelConfig {
            pick_region: set.manifest().pick_region,
            ..cfg.model.clone()
        },
        ..cfg.clone()
    };
    validate(set, cfg)?;
    let dir = ModelDir::create(model_dir)?;
    let device = Device::flex().autodiff();
    let lineage = ShardLineage::of(set);

    let (mut net, mut optim, mut state, resumed) = match dir.load_state()? {
        Some(state) => {
            check_same_run(&dir, &state, cfg, &lineage)?;
            let (net, optim) = dir.load_training(cfg, &device)?;
            (net, optim, state, true)
        }
        None => {
            device.seed(cfg.seed);
            let mut net = InverseNet::new(&cfg.model, &device);
            if let Some(path) = &cfg.init_weights {
                net = checkpoint::load_init_weights(net, path)?;
            }
            let state = TrainState::new(cfg.clone(), lineage.clone());
            (net, AdamConfig::new().init(), state, false)
        }
    };
    if state.finished.is_some() {
        return Ok(TrainOutcome {
            stop: StopReason::AlreadyFinished,
            card: dir.load_card()?,
            resumed,
        });
    }

    let started = Instant::now();
    let mut steps_this_run = 0u64;
    let loss_fn = CrossEntropyLossConfig::new().init(&device);
    let side = cfg.model.input_size as usize;
    let steps_per_epoch = set.samples(Split::Train).div_ceil(cfg.batch_size as u64);

    while state.epoch < cfg.max_epochs {
        let epoch_started = Instant::now();
        let reader = set.reader(
            Split::Train,
            &ReadOptions {
                epoch_shuffle: Some(epoch_seed(cfg.seed, state.epoch)),
                ..ReadOptions::default()
            },
        )?;
        let mut batches = Batches::new(reader, cfg.batch_size);
        batches.skip_batches(state.step_in_epoch)?;
        let mut seen_in_run = 0u64;
        while let Some(batch) = batches.next_batch()? {
            // Freeze at the start of the schedule, thaw once when it ends; untouched otherwise.
            if cfg.freeze_stream_steps > 0 && state.global_step <= cfg.freeze_stream_steps {
                net = net.set_stream_trainable(state.global_step == cfg.freeze_stream_steps);
            }
            let BatchTensors {
                before,
                after,
                pick,
                theta,
                length,
                offsets,
            } = batch.tensors(side, &device);
            let labels = TeacherLabels {
                pick: pick.clone(),
                theta: theta.clone(),
                length: length.clone(),
            };
            let (logits, tape) = net.forward_teacher(before, after, labels);
            let lo = logits.offsets.map(|predicted| offset_loss(predicted, offsets));
            let lp = loss_fn.forward(logits.pick, pick);
            let lt = loss_fn.forward(logits.theta, theta);
            let ll = loss_fn.forward(logits.length, length);
            let losses = HeadLosses {
                pick: scalar(&lp),
                theta: scalar(&lt),
                length: scalar(&ll),
                offsets: lo.as_ref().map_or(0.0, scalar),
            };
            let loss = lp + lt + ll;
            let loss = match lo {
                Some(lo) => loss + lo,
                None => loss,
            };
            let grads = tape.gradients(loss, &net)?;
            net = optim.step(cfg.learning_rate, net, grads);

            state.step_in_epoch += 1;
            state.global_step += 1;
            state.epoch_losses.add(&losses, batch.len());
            steps_this_run += 1;
            seen_in_run += batch.len() as u64;

            let rate = seen_in_run as f64 / epoch_started.elapsed().as_secs_f64().max(1e-9);
            let left = steps_per_epoch.saturating_sub(state.step_in_epoch) * cfg.batch_size as u64;
            on_progress(&Progress {
                epoch: state.epoch,
                max_epochs: cfg.max_epochs,
                step_in_epoch: state.step_in_epoch,
                steps_per_epoch,
                global_step: state.global_step,
                loss: state.epoch_losses.mean(),
                samples_per_s: rate,
                epoch_eta_s: left as f64 / rate.max(1e-9),
            });

            if limits.abort_after_steps.is_some_and(|n| steps_this_run >= n) {
                return Ok(TrainOutcome {
                    stop: StopReason::Aborted,
                    card: Card::from_state(&state),
                    resumed,
                });
            }
            if out_of_time(limits, started) {
                dir.save_training(&net, &optim, &state)?;
                return Ok(TrainOutcome {
                    stop: StopReason::TimeLimit,
                    card: dir.write_card(&state)?,
                    resumed,
                });
            }
            if state.global_step % cfg.checkpoint_every_steps.max(1) == 0 {
                dir.save_training(&net, &optim, &state)?;
            }
        }

        let val = validate_epoch(&net.valid(), set, cfg, &Device::flex())?;
        let record = EpochRecord {
            epoch: state.epoch,
            steps: state.global_step,
            train_loss: state.epoch_losses.mean(),
            val_loss: val.losses,
            val_accuracy: val.accuracy,
            val_offsets_at_centres: val.offsets_at_centres,
            val_decoded: Some(val.decoded),
            seconds: epoch_started.elapsed().as_secs_f64(),
            samples_per_s: seen_in_run as f64 / epoch_started.elapsed().as_secs_f64().max(1e-9),
        };
        let improved = state
            .best
            .as_ref()
            .is_none_or(|b| record.val_loss.total() < b.val_loss.total());
        if improved {
            dir.save_best(&net)?;
            state.best = Some(record.clone());
            state.epochs_since_best = 0;
        } else {
            state.epochs_since_best += 1;
        }
        state.history.push(record);
        state.epoch += 1;
        state.step_in_epoch = 0;
        state.epoch_losses = Default::default();
        if state.epochs_since_best >= cfg.patience {
            state.finished = Some(StopReason::EarlyStopping);
        } else if state.epoch >= cfg.max_epochs {
            state.finished = Some(StopReason::MaxEpochs);
        }
        dir.save_training(&net, &optim, &state)?;
        dir.write_card(&state)?;
        if state.finished.is_some() {
            break;
        }
        if out_of_time(limits, started) {
            return Ok(TrainOutcome {
                stop: StopReason::TimeLimit,
                card: dir.load_card()?,
                resumed,
            });
        }
    }
    Ok(TrainOutcome {
        stop: state.finished.unwrap_or(StopReason::MaxEpochs),
        card: dir.load_card()?,
        resumed,
    })
}

fn out_of_time(limits: RunLimits, started: Instant) -> bool {
    limits
        .max_minutes
        .is_some_and(|m| started.elapsed().as_secs_f64() >= m * 60.0)
}

/// The shuffle seed of one epoch: distinct per epoch, fixed by the run's seed.
pub fn epoch_seed(seed: u64, epoch: u32) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(u64::from(epoch) + 1)
}

fn validate(set: &ShardSet, cfg: &TrainConfig) -> Result<()> {
    let shard_side = set.manifest().input_size;
    if shard_side != cfg.model.input_size {
        return Err(TrainError::Config(format!(
            "the shards in {} hold {shard_side}×{shard_side} images but the model `{}` takes {}×{}; \
             build shards with --input-size {}",
            set.dir().display(),
            cfg.model.name,
            cfg.model.input_size,
            cfg.model.input_size,
            cfg.model.input_size
        )));
    }
    if cfg.model.final_map_side().is_none() {
        return Err(TrainError::Config(format!(
            "the model's convolutions shrink a {}-pixel input to nothing; use a larger input size",
            cfg.model.input_size
        )));
    }
    if cfg.batch_size == 0 {
        return Err(TrainError::Config("batch size must be at least 1".into()));
    }
    for (split, what) in [(Split::Train, "training"), (Split::Val, "validation")] {
        if set.samples(split) == 0 {
            return Err(TrainError::Config(format!(
                "the shard set {} has no {what} pairs; collect and ingest more episodes, or raise \
                 [ingest] val_per_mille and re-ingest with --force (validation takes whole episodes)",
                set.dir().display()
            )));
        }
    }
    Ok(())
}

/// A resumed run must be the same run: same configuration and same shards.
fn check_same_run(dir: &ModelDir, state: &TrainState, cfg: &TrainConfig, lineage: &ShardLineage) -> Result<()> {
    if &state.config != cfg || state.shards.set_id != lineage.set_id {
        return Err(TrainError::Config(format!(
            "{} holds a run with a different configuration or shard set ({}); \
             choose another --model-dir, or delete that directory to start over",
            dir.path().display(),
            state.shards.set_id
        )));
    }
    Ok(())
}

fn scalar(t: &Tensor<1>) -> f64 {
    f64::from(t.clone().into_scalar::<f32>())
}

/// The offsets' part of the objective: the offsets predicted inside the true classes against the
/// actions' own, squared error summed over the four components and averaged over the batch
/// (bins²). Weighted 1 beside the cross-entropies: its gradient per output is about an error's
/// size (up to 1), as a cross-entropy's per logit is.
fn offset_loss(predicted: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let error = predicted - target;
    (error.clone() * error).sum_dim(1).mean()
}

/// What [`validate_epoch`] measures.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    /// Teacher-forced losses.
    pub losses: HeadLosses,
    /// Chained argmax accuracy.
    pub accuracy: Accuracy,
    /// For a model with bin offsets, `losses.offsets` of all-zero offsets on the same pairs.
    pub offsets_at_centres: Option<f64>,
    /// The chained predictions, decoded (at their offsets, or the bins' centres), against the
    /// recorded actions.
    pub decoded: DecodedError,
}

/// Teacher-forced losses and chained-argmax accuracy over the whole validation split.
pub fn validate_epoch(net: &InverseNet, set: &ShardSet, cfg: &TrainConfig, device: &Device) -> Result<Validation> {
    let side = cfg.model.input_size as usize;
    let loss_fn = CrossEntropyLossConfig::new().init(device);
    let mut batches = Batches::new(set.reader(Split::Val, &ReadOptions::default())?, cfg.batch_size.max(64));
    let mut losses = LossMeans::default();
    let mut at_centres = LossMeans::default();
    let mut acc = AccuracyCounter::default();
    let mut decoded = DecodedErrorCounter::default();
    while let Some(batch) = batches.next_batch()? {
        let BatchTensors {
            before,
            after,
            pick,
            theta,
            length,
            offsets,
        } = batch.tensors(side, device);
        let joint = net.joint_features(before, after);
        let pick_oh = pick.clone().one_hot::<2>(PICK_CLASSES as usize).float();
        let theta_oh = theta.clone().one_hot::<2>(THETA_BINS as usize).float();
        let pick_logits = net.pick_logits(joint.clone());
        let theta_teacher = net.theta_logits(joint.clone(), pick_oh.clone());
        let length_teacher = net.length_logits(joint.clone(), pick_oh.clone(), theta_oh.clone());
        let length_oh = length.clone().one_hot::<2>(LENGTH_BINS as usize).float();
        let lo = net
            .class_offsets(joint.clone(), pick_oh, theta_oh, length_oh)
            .map(|predicted| offset_loss(predicted, offsets.clone()));
        if lo.is_some() {
            let zero = (offsets.clone() * offsets).sum_dim(1).mean();
            at_centres.add(
                &HeadLosses {
                    offsets: scalar(&zero),
                    ..HeadLosses::default()
                },
                batch.len(),
            );
        }
        losses.add(
            &HeadLosses {
                pick: scalar(&loss_fn.forward(pick_logits.clone(), pick)),
                theta: scalar(&loss_fn.forward(theta_teacher, theta)),
                length: scalar(&loss_fn.forward(length_teacher, length)),
                offsets: lo.as_ref().map_or(0.0, scalar),
            },
            batch.len(),
        );
        let predictions = chained_predictions(net, joint, pick_logits);
        for ((pred, offsets), (truth, sample)) in predictions.iter().zip(batch.labels.iter().zip(&batch.samples)) {
            acc.add(pred, truth);
            decoded.add((pred, offsets), (truth, &sample.offsets));
        }
    }
    Ok(Validation {
        losses: losses.mean(),
        accuracy: acc.finish(),
        offsets_at_centres: net.has_offsets().then(|| at_centres.mean().offsets),
        decoded: decoded.finish(),
    })
}

/// Argmax pick, then argmax direction given it, then argmax length given both; and the chosen
/// classes' offsets (zero for a model without them).
fn chained_predictions(
    net: &InverseNet,
    joint: Tensor<2>,
    pick_logits: Tensor<2>,
) -> Vec<(DiscreteAction, BinOffsets)> {
    let picks = argmax_rows(pick_logits);
    let chain = Chained::after_picks(net, joint, &picks);
    (0..picks.len()).map(|i| chain.action(i)).collect()
}

/// The heads after the pick, chained on given pick classes as inference chains them: each head's
/// argmax fed as a one-hot to the next, then the offsets inside the chosen classes.
pub(crate) struct Chained {
    pub picks: Vec<usize>,
    pub thetas: Vec<usize>,
    pub lengths: Vec<usize>,
    pub theta_logits: Tensor<2>,
    pub length_logits: Tensor<2>,
    /// `None` for a model without offset heads.
    pub offsets: Option<Vec<BinOffsets>>,
}

impl Chained {
    pub(crate) fn after_picks(net: &InverseNet, joint: Tensor<2>, picks: &[usize]) -> Self {
        let device = joint.device();
        let pick_oh = one_hot_rows(picks, PICK_CLASSES as usize, &device);
        let theta_logits = net.theta_logits(joint.clone(), pick_oh.clone());
        let thetas = argmax_rows(theta_logits.clone());
        let theta_oh = one_hot_rows(&thetas, THETA_BINS as usize, &device);
        let length_logits = net.length_logits(joint.clone(), pick_oh.clone(), theta_oh.clone());
        let lengths = argmax_rows(length_logits.clone());
        let length_oh = one_hot_rows(&lengths, LENGTH_BINS as usize, &device);
        let offsets = net.class_offsets(joint, pick_oh, theta_oh, length_oh).map(offset_rows);
        Self {
            picks: picks.to_vec(),
            thetas,
            lengths,
            theta_logits,
            length_logits,
            offsets,
        }
    }

    /// Row `i`'s classes and offsets (zero offsets without offset heads).
    pub(crate) fn action(&self, i: usize) -> (DiscreteAction, BinOffsets) {
        let o = self.offsets.as_ref().map_or_else(BinOffsets::default, |o| o[i]);
        (discrete(self.picks[i], self.thetas[i], self.lengths[i]), o)
    }
}

/// The rows of a `[batch, 4]` tensor of offsets, each clamped into its bin.
pub(crate) fn offset_rows(t: Tensor<2>) -> Vec<BinOffsets> {
    let (_, k, v) = to_rows(t);
    v.chunks_exact(k.max(1))
        .map(|r| BinOffsets::clamped([r[0], r[1], r[2], r[3]]))
        .collect()
}

pub(crate) fn discrete(pick: usize, theta: usize, length: usize) -> DiscreteAction {
    // Indices come from argmax over exactly PICK_CLASSES / THETA_BINS / LENGTH_BINS columns.
    DiscreteAction {
        pick: PickClass::new(pick as u32).expect("argmax over 400 pick logits"),
        theta: ThetaBin::new(theta as u32).expect("argmax over 36 direction logits"),
        length: LengthBin::new(length as u32).expect("argmax over 10 length logits"),
    }
}

pub(crate) fn argmax_rows(t: Tensor<2>) -> Vec<usize> {
    let (_, k, v) = to_rows(t);
    v.chunks_exact(k.max(1))
        .map(|row| {
            row.iter()
                .enumerate()
                .fold(
                    (0, f32::NEG_INFINITY),
                    |best, (i, &x)| if x > best.1 { (i, x) } else { best },
                )
                .0
        })
        .collect()
}

pub(crate) fn one_hot_rows(idx: &[usize], classes: usize, device: &Device) -> Tensor<2> {
    labels_to_tensor(idx.iter().map(|&i| i as u32), device)
        .one_hot::<2>(classes)
        .float()
}

/// Samples grouped into batches, in reader order.
struct Batches<I> {
    reader: I,
    size: usize,
}

struct Batch {
    samples: Vec<Sample>,
    labels: Vec<DiscreteAction>,
}

/// A batch as the network takes it.
struct BatchTensors {
    before: Tensor<4>,
    after: Tensor<4>,
    pick: LabelT,
    theta: LabelT,
    length: LabelT,
    /// `[batch, 4]`: each action's offsets inside its bins.
    offsets: Tensor<2>,
}

impl Batch {
    fn len(&self) -> usize {
        self.samples.len()
    }

    fn tensors(&self, side: usize, device: &Device) -> BatchTensors {
        let offsets: Vec<f32> = self.samples.iter().flat_map(|s| s.offsets.to_array()).collect();
        BatchTensors {
            before: images_to_tensor(self.samples.iter().map(|s| s.before.as_slice()), side, device),
            after: images_to_tensor(self.samples.iter().map(|s| s.after.as_slice()), side, device),
            pick: labels_to_tensor(self.labels.iter().map(|l| l.pick.index()), device),
            theta: labels_to_tensor(self.labels.iter().map(|l| l.theta.index()), device),
            length: labels_to_tensor(self.labels.iter().map(|l| l.length.index()), device),
            offsets: Tensor::from_data(TensorData::new(offsets, [self.len(), 4]), device),
        }
    }
}

type LabelT = Tensor<1, burn::tensor::Int>;

impl<I: Iterator<Item = std::result::Result<Sample, ropeline_shard::ShardError>>> Batches<I> {
    fn new(reader: I, size: usize) -> Self {
        Self { reader, size }
    }

    fn skip_batches(&mut self, n: u64) -> Result<()> {
        for _ in 0..n * self.size as u64 {
            if self.reader.next().transpose()?.is_none() {
                break;
            }
        }
        Ok(())
    }

    fn next_batch(&mut self) -> Result<Option<Batch>> {
        let mut samples = Vec::with_capacity(self.size);
        while samples.len() < self.size {
            match self.reader.next().transpose()? {
                Some(s) => samples.push(s),
                None => break,
            }
        }
        if samples.is_empty() {
            return Ok(None);
        }
        let labels = samples.iter().map(|s| s.label).collect();
        Ok(Some(Batch { samples, labels }))
    }
}
