//! `ropeline train` (flags into a [`TrainJob`], `crate::jobs::train`) and `ropeline predict`
//! (a trained model's action between two images).

use std::path::PathBuf;

use anyhow::{Context, Result};
use ropeline_schemas::policy::Observation;
use ropeline_train::InverseModel;

use crate::Outcome;
use crate::config::{Config, TrainKnobs, TrainOverrides};
use crate::jobs::family::Family;
use crate::jobs::train::TrainJob;
use crate::jobs::train_spatial::SpatialTrainJob;

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Model directory (default `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    #[command(flatten)]
    pub knobs: TrainKnobs,
    /// Side of the model input in pixels (16..=512; default `[train] input_size`, else the
    /// preset's: cpu 64, paper 227). The shards are built at this size.
    #[arg(long)]
    pub input_size: Option<u32>,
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
    /// The model family: `paper` (the paper's Siamese network, `[train]`) or `spatial` (the
    /// fully convolutional pick-map model, `[train.spatial]`; `--model`, `--input-size`,
    /// `--bin-offsets`, `--init-weights` and `--patience` are the paper family's).
    #[arg(long, default_value = "paper")]
    pub family: Family,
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

impl TrainArgs {
    pub fn job(&self, config: &Config) -> Result<TrainJob> {
        let overrides = TrainOverrides {
            knobs: self.knobs.clone(),
            patience: self.patience,
            seed: self.seed,
            init_weights: self.init_weights.clone(),
            input_size: self.input_size,
        };
        Ok(TrainJob {
            model_dir: self
                .model_dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(&config.train.model_dir)),
            train: config.train.train_config(&overrides)?,
            shard_dir: self.shard_dir.clone(),
            snapshot: self.snapshot,
            max_minutes: self.max_minutes,
            baseline: !self.no_baseline,
        })
    }
}

impl TrainArgs {
    /// The spatial family's job (`--family spatial`).
    pub fn spatial_job(&self, config: &Config) -> Result<SpatialTrainJob> {
        let section = &config.train.spatial;
        Ok(SpatialTrainJob {
            model_dir: self
                .model_dir
                .clone()
                .unwrap_or_else(|| PathBuf::from(&section.model_dir)),
            train: section.train_config(&self.knobs, self.seed.unwrap_or(config.train.seed))?,
            shard_dir: self.shard_dir.clone(),
            snapshot: self.snapshot,
            max_minutes: self.max_minutes,
        })
    }
}

/// `ropeline predict`: the action a trained model predicts between two images.
pub fn predict(args: PredictArgs, config: &Config) -> Result<Outcome> {
    let dir = args.model.unwrap_or_else(|| PathBuf::from(&config.train.model_dir));
    let model = InverseModel::load(&dir).with_context(|| format!("loading the model in {}", dir.display()))?;
    let (cs, current) = super::read_png_rgb(&args.current)?;
    let (gs, goal) = super::read_png_rgb(&args.goal)?;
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
