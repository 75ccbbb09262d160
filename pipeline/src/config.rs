//! `ropeline.toml`: the configuration every command reads, with documented defaults.
//!
//! Precedence, lowest first: built-in defaults, the TOML file (`--config`, `ROPELINE_CONFIG`, or
//! `./ropeline.toml` if present), `ROPELINE_<SECTION>_<KEY>` environment variables (for example
//! `ROPELINE_STORE_ROOT=/data/store` sets `[store] root`), and command-line flags.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_train::TrainConfig;
use ropeline_train::config::PAPER_FREEZE_STREAM_STEPS;
use ropeline_train::model::ModelConfig;
use ropeline_train::spatial::{SpatialConfig, SpatialTrainConfig};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour};
use serde::{Deserialize, Serialize};

/// The whole configuration. Sections not listed here are rejected, so a typo is an error.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub store: StoreConfig,
    pub jobs: JobsConfig,
    pub robot: RobotSection,
    pub collect: CollectSection,
    /// `[ingest]`: see `ropeline_ingest::IngestConfig`.
    pub ingest: ropeline_ingest::IngestConfig,
    pub shard: ShardSection,
    pub train: TrainSection,
}

/// `[robot]`: how the commands that drive a robot on the bus (`ropeline collect`, active rounds)
/// talk to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotSection {
    /// The robot's key space: `"ropeline"` (ropeline's own), `"rmw_zenoh"` (a ROS 2 robot on
    /// rmw_zenoh) or `"ros2dds"` (a ROS 2 robot behind zenoh-bridge-ros2dds); see docs/ros2.md.
    pub key_space: String,
    /// The ROS 2 domain id (`ROS_DOMAIN_ID`) of an rmw_zenoh robot.
    pub domain_id: u32,
}

impl Default for RobotSection {
    fn default() -> Self {
        RobotSection {
            key_space: "ropeline".into(),
            domain_id: 0,
        }
    }
}

/// `[collect]`: how collections (`ropeline collect`, active rounds, `ropeline reproduce`) write
/// their MCAP logs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollectSection {
    /// Start a new log file once this many MiB of messages went into the current one.
    pub rotate_mb: u64,
}

impl Default for CollectSection {
    fn default() -> Self {
        CollectSection { rotate_mb: 1024 }
    }
}

impl CollectSection {
    /// The rotation size in bytes (at least 1 MiB).
    pub fn rotate_bytes(&self) -> u64 {
        self.rotate_mb.max(1) << 20
    }
}

/// `[shard]`: how `ropeline shard` (and `ropeline train`) cut a snapshot into training shards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShardSection {
    /// Side of the square model input, pixels: frames are resized to input_size × input_size.
    pub input_size: u32,
    /// Samples per shard file (the last shard of a split may be short).
    pub samples_per_shard: u32,
    /// Seed of the build-time shuffle (and of the order nested random subsets are cut from).
    pub seed: u64,
    /// Train on this many random interactions only, a seeded subset nested in every larger one
    /// (`ropeline reproduce`'s learning curve); see `ropeline_shard::ShardConfig::random_subset`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub random_subset: Option<u64>,
    /// The sources that make the validation set (default: all used): `["random"]` keeps one
    /// fixed validation set while active data joins training.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub val_sources: Option<Vec<ropeline_schemas::Source>>,
    /// What the pick classes are cells of: `"image"` (the paper's grid over the whole image) or
    /// `"workspace"` (over where this snapshot's picks lie, rows aligned on the reset rope); see
    /// `ropeline_shard::PickGrid`. The model trained on the shards records the region.
    #[serde(skip_serializing_if = "ropeline_shard::PickGrid::is_image")]
    pub pick_grid: ropeline_shard::PickGrid,
}

impl Default for ShardSection {
    fn default() -> Self {
        let d = ropeline_shard::ShardConfig::default();
        ShardSection {
            input_size: d.input_size,
            samples_per_shard: d.samples_per_shard,
            seed: d.seed,
            random_subset: None,
            val_sources: None,
            pick_grid: d.pick_grid,
        }
    }
}

impl ShardSection {
    /// The shard configuration of this section, with the other keys at their defaults.
    pub fn shard_config(&self) -> ropeline_shard::ShardConfig {
        ropeline_shard::ShardConfig {
            input_size: self.input_size,
            samples_per_shard: self.samples_per_shard,
            seed: self.seed,
            random_subset: self.random_subset,
            val_sources: self.val_sources.clone(),
            pick_grid: self.pick_grid,
            ..ropeline_shard::ShardConfig::default()
        }
    }
}

/// `[train]`: the inverse model and how it is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSection {
    /// Where `ropeline train` writes the model, its card and its checkpoints.
    pub model_dir: String,
    /// Stream preset: `cpu` (64×64 input, sized for a small CPU) or `paper` (AlexNet-like, 227×227).
    pub model: String,
    /// Side of the model input, pixels, when not the preset's: the `cpu` preset's 64 px makes the
    /// rope thinner than a pixel, and this measures what a larger input buys on the same data.
    /// The shards are built at this size too.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_size: Option<u32>,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_epochs: u32,
    /// Early stopping: epochs without a lower validation loss before training stops.
    pub patience: u32,
    pub seed: u64,
    pub checkpoint_every_steps: u64,
    /// Steps the streams stay frozen when they start from `--init-weights` (default: the paper's
    /// [`PAPER_FREEZE_STREAM_STEPS`]). A run without them freezes nothing whatever this says
    /// ([`TrainSection::train_config`] passes 0, which is also `TrainConfig`'s default): frozen
    /// random streams would not learn.
    pub freeze_stream_steps: u64,
    /// Also regress each action's offsets inside its bins (not in the paper; see
    /// `ropeline_train::model`): decoded picks, directions and lengths then lie where the model
    /// puts them inside the chosen bins instead of at the bins' centres.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub bin_offsets: bool,
    /// `[train.spatial]`: the spatial model family (`ropeline train --family spatial`).
    pub spatial: SpatialSection,
}

/// `[train.spatial]`: the spatial model (`ropeline_train::spatial`), trained by
/// `ropeline train --family spatial` on shards built at its own input size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpatialSection {
    /// Where the spatial model, its card and its checkpoint go.
    pub model_dir: String,
    /// Side of the input and of the pick map, pixels (a multiple of 8).
    pub input_size: u32,
    pub learning_rate: f64,
    pub batch_size: usize,
    pub max_epochs: u32,
    pub patience: u32,
    /// Largest shift of the augmentation, input pixels (0: none).
    pub max_shift_px: i32,
    /// The rope's and the table's colours, for the pick mask (`red`, `white_jute`, `black_cotton`;
    /// `green`, `white`).
    pub rope: RopeColour,
    pub table: TableColour,
    /// Validation pairs measured after every epoch (0: all).
    pub val_pairs: usize,
}

impl Default for SpatialSection {
    fn default() -> Self {
        let t = SpatialTrainConfig::default();
        Self {
            model_dir: "data/generated/spatial-model".into(),
            input_size: t.model.input_size,
            learning_rate: t.learning_rate,
            batch_size: t.batch_size,
            max_epochs: t.max_epochs,
            patience: t.patience,
            max_shift_px: t.max_shift_px,
            rope: RopeColour::Red,
            table: TableColour::Green,
            val_pairs: t.val_pairs,
        }
    }
}

impl SpatialSection {
    /// The spatial training configuration of this section with the knobs and `seed` applied.
    pub fn train_config(&self, knobs: &TrainKnobs, seed: u64) -> Result<SpatialTrainConfig> {
        let model = SpatialConfig {
            input_size: self.input_size,
            ..SpatialConfig::standard()
        };
        if let Some(problem) = model.problem() {
            bail!("[train.spatial]: {problem}");
        }
        Ok(SpatialTrainConfig {
            model,
            learning_rate: knobs.learning_rate.unwrap_or(self.learning_rate),
            batch_size: knobs.batch_size.unwrap_or(self.batch_size),
            max_epochs: knobs.max_epochs.unwrap_or(self.max_epochs),
            patience: self.patience,
            seed,
            max_shift_px: self.max_shift_px,
            segment: SegmentConfig::for_presets(self.rope, self.table),
            val_pairs: self.val_pairs,
            ..SpatialTrainConfig::default()
        })
    }
}

impl Default for TrainSection {
    fn default() -> Self {
        let t = TrainConfig::default();
        Self {
            model_dir: "data/generated/model".into(),
            model: t.model.name.clone(),
            input_size: None,
            learning_rate: t.learning_rate,
            batch_size: t.batch_size,
            max_epochs: t.max_epochs,
            patience: t.patience,
            seed: t.seed,
            checkpoint_every_steps: t.checkpoint_every_steps,
            freeze_stream_steps: PAPER_FREEZE_STREAM_STEPS,
            bin_offsets: t.model.bin_offsets,
            spatial: SpatialSection::default(),
        }
    }
}

/// The training knobs a command may override (unset: `[train]`'s value), shared by `train` and
/// `active-round`.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, Serialize, Deserialize)]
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
    /// Regress the actions' offsets inside their bins (`--bin-offsets`, or `--bin-offsets false`
    /// against `[train] bin_offsets = true`).
    #[arg(long, num_args = 0..=1, default_missing_value = "true")]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bin_offsets: Option<bool>,
}

/// Everything a training run may override beyond the knobs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainOverrides {
    pub knobs: TrainKnobs,
    pub patience: Option<u32>,
    pub seed: Option<u64>,
    /// Start the streams from these weights, frozen for `freeze_stream_steps` steps.
    pub init_weights: Option<PathBuf>,
    /// The model's input side instead of `[train] input_size` or the preset's.
    pub input_size: Option<u32>,
}

/// Input sides a model may be trained at: below 16 px the rope is gone, above 512 px one pair
/// no longer fits a CPU batch; the frames themselves are 240 px.
pub const INPUT_SIZE_RANGE: std::ops::RangeInclusive<u32> = 16..=512;

impl TrainSection {
    /// The training configuration of this section with `o` applied.
    pub fn train_config(&self, o: &TrainOverrides) -> Result<TrainConfig> {
        let preset = o.knobs.model.as_deref().unwrap_or(&self.model);
        let mut model = ModelConfig::preset(preset)
            .with_context(|| format!("unknown model preset `{preset}`; use cpu or paper"))?;
        if let Some(side) = o.input_size.or(self.input_size) {
            model = at_input_size(model, side)?;
        }
        model.bin_offsets = o.knobs.bin_offsets.unwrap_or(self.bin_offsets);
        Ok(TrainConfig {
            model,
            learning_rate: o.knobs.learning_rate.unwrap_or(self.learning_rate),
            batch_size: o.knobs.batch_size.unwrap_or(self.batch_size),
            max_epochs: o.knobs.max_epochs.unwrap_or(self.max_epochs),
            patience: o.patience.unwrap_or(self.patience),
            seed: o.seed.unwrap_or(self.seed),
            checkpoint_every_steps: self.checkpoint_every_steps,
            freeze_stream_steps: if o.init_weights.is_some() {
                self.freeze_stream_steps
            } else {
                0
            },
            init_weights: o.init_weights.clone(),
        })
    }
}

/// The preset `model` at input side `side`, checked: in [`INPUT_SIZE_RANGE`] and large enough
/// that the convolutions leave at least a 1×1 map (the stream's last layer is sized by that map).
fn at_input_size(model: ModelConfig, side: u32) -> Result<ModelConfig> {
    if !INPUT_SIZE_RANGE.contains(&side) {
        bail!(
            "input size {side} is not in {}..={} pixels; pass --input-size (or set [train] input_size) in that range",
            INPUT_SIZE_RANGE.start(),
            INPUT_SIZE_RANGE.end()
        );
    }
    let resized = ModelConfig {
        input_size: side,
        ..model
    };
    if resized.final_map_side().is_none() {
        bail!(
            "the `{}` preset's convolutions shrink a {side}×{side} input to nothing; use a larger --input-size",
            resized.name
        );
    }
    Ok(resized)
}

/// `[store]`: where the episode store lives and how its files are written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StoreConfig {
    /// Store root: a local directory or an object-store URL (`file:///...`, `memory://name`).
    pub root: String,
    /// Rows per Parquet row group, at most.
    pub row_group_rows: usize,
    /// Bytes per Parquet row group, at most (image tables reach this first).
    pub row_group_bytes: usize,
    /// zstd compression level of the store's Parquet files, 1..=22.
    pub zstd_level: i32,
    /// Retries of a commit that lost a race with another writer, re-applied on the new snapshot.
    pub commit_retries: u32,
}

impl Default for StoreConfig {
    fn default() -> Self {
        let w = ropeline_store::WriteOptions::default();
        StoreConfig {
            root: "data/generated/store".into(),
            row_group_rows: w.row_group_rows,
            row_group_bytes: w.row_group_bytes,
            zstd_level: w.zstd_level,
            commit_retries: 3,
        }
    }
}

impl StoreConfig {
    pub fn write_options(&self) -> ropeline_store::WriteOptions {
        ropeline_store::WriteOptions {
            row_group_rows: self.row_group_rows,
            row_group_bytes: self.row_group_bytes,
            zstd_level: self.zstd_level,
        }
    }
}

/// `[jobs]`: where scheduled jobs keep their logs (and the locks of URL stores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JobsConfig {
    /// Directory for per-run log files, and for the job locks of URL stores (a local store keeps
    /// its jobs' locks in its own `_locks/` side folder).
    pub dir: String,
}

impl Default for JobsConfig {
    fn default() -> Self {
        JobsConfig {
            dir: "data/generated/jobs".into(),
        }
    }
}

const ENV_PREFIX: &str = "ROPELINE_";

impl Config {
    /// Loads defaults, then the file, then the environment.
    pub fn load(explicit: Option<&Path>) -> Result<Config> {
        let path = explicit.map(Path::to_path_buf).or_else(|| {
            let local = PathBuf::from("ropeline.toml");
            local.is_file().then_some(local)
        });
        let mut table = match &path {
            Some(p) => {
                let text =
                    std::fs::read_to_string(p).with_context(|| format!("cannot read config file {}", p.display()))?;
                toml::from_str::<toml::Table>(&text)
                    .with_context(|| format!("config file {} is not valid TOML", p.display()))?
            }
            None => toml::Table::new(),
        };
        apply_env(&mut table, std::env::vars())?;
        let where_ = path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "the environment".into());
        toml::Value::Table(table)
            .try_into::<Config>()
            .with_context(|| format!("invalid configuration from {where_}: see data/ropeline.toml for every key"))
    }
}

/// Overlays `ROPELINE_<SECTION>_<KEY>=value` variables onto the TOML table. Values are parsed as
/// TOML (numbers, booleans) where they parse, and taken as strings otherwise.
fn apply_env(table: &mut toml::Table, vars: impl Iterator<Item = (String, String)>) -> Result<()> {
    for (name, value) in vars {
        let Some(rest) = name.strip_prefix(ENV_PREFIX) else {
            continue;
        };
        // Not configuration: the config file, the log filter, test failpoints, and the binary
        // that serves the simulator (`simnode::ropeline_binary`).
        if rest == "CONFIG" || rest == "LOG" || rest == "FAILPOINT" || rest == "BIN" {
            continue;
        }
        let Some((section, key)) = rest.split_once('_') else {
            bail!("environment variable {name} should be ROPELINE_<SECTION>_<KEY>, e.g. ROPELINE_STORE_ROOT");
        };
        let parsed = toml::from_str::<toml::Table>(&format!("v = {value}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.clone()));
        let section = table
            .entry(section.to_ascii_lowercase())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(section) = section.as_table_mut() else {
            bail!("environment variable {name} names a config section that is not a table");
        };
        section.insert(key.to_ascii_lowercase(), parsed);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_overrides_file_values() {
        let mut t: toml::Table = toml::from_str("[store]\nroot = 'a'\nzstd_level = 3\n").unwrap();
        let vars = vec![
            ("ROPELINE_STORE_ROOT".to_string(), "/x/y".to_string()),
            ("ROPELINE_STORE_COMMIT_RETRIES".to_string(), "9".to_string()),
            ("HOME".to_string(), "/root".to_string()),
        ];
        apply_env(&mut t, vars.into_iter()).unwrap();
        let c: Config = toml::Value::Table(t).try_into().unwrap();
        assert_eq!(c.store.root, "/x/y");
        assert_eq!(c.store.commit_retries, 9);
        assert_eq!(c.store.zstd_level, 3);
    }

    #[test]
    fn unknown_keys_are_errors() {
        let t: toml::Table = toml::from_str("[store]\nrot = 'a'\n").unwrap();
        assert!(toml::Value::Table(t).try_into::<Config>().is_err());
    }

    #[test]
    fn train_input_size_comes_from_the_flag_then_the_file_then_the_preset() {
        let preset = TrainSection::default()
            .train_config(&TrainOverrides::default())
            .unwrap();
        assert_eq!(preset.model.input_size, ModelConfig::cpu().input_size);
        let c: Config = toml::from_str("[train]\ninput_size = 96\n").unwrap();
        let from_file = c.train.train_config(&TrainOverrides::default()).unwrap();
        assert_eq!(from_file.model.input_size, 96);
        assert_eq!(from_file.model.convs, ModelConfig::cpu().convs);
        let flag = TrainOverrides {
            input_size: Some(128),
            ..TrainOverrides::default()
        };
        assert_eq!(c.train.train_config(&flag).unwrap().model.input_size, 128);
    }

    #[test]
    fn train_input_sizes_out_of_range_or_too_small_for_the_preset_are_errors() {
        let at = |model: &str, side| {
            let o = TrainOverrides {
                knobs: TrainKnobs {
                    model: Some(model.into()),
                    ..TrainKnobs::default()
                },
                input_size: Some(side),
                ..TrainOverrides::default()
            };
            TrainSection::default().train_config(&o)
        };
        assert!(at("cpu", 16).is_ok());
        let small = at("cpu", 8).unwrap_err().to_string();
        assert!(small.contains("16..=512"), "{small}");
        assert!(at("cpu", 513).is_err());
        // The paper's stream (11×11 stride 4 and three pools) needs more than 16 px.
        let shrunk = at("paper", 32).unwrap_err().to_string();
        assert!(shrunk.contains("shrink"), "{shrunk}");
        assert!(at("paper", 227).is_ok());
    }

    #[test]
    fn the_committed_example_config_is_the_default() {
        let text = include_str!("../../data/ropeline.toml");
        let c: Config = toml::from_str(text).unwrap();
        assert_eq!(c, Config::default());
    }
}
