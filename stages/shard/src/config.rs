//! What goes into a shard set: below the builder, the shard format and the reader, which all name it.

use ropeline_schemas::Source;
use serde::{Deserialize, Serialize};

use crate::error::{Result, ShardError};

/// What goes into a shard set. Together with the snapshot id it determines the set id.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShardConfig {
    /// Side of the square model input, pixels: frames are resized to `input_size × input_size`.
    pub input_size: u32,
    /// Samples per shard file (the last shard of a split may be short).
    pub samples_per_shard: u32,
    /// Seed of the build-time shuffle.
    pub seed: u64,
    /// Transitions of these sources are used.
    pub sources: Vec<Source>,
    /// Drop transitions with any quality flag (pick_missed_rope, barely_moved,
    /// rope_left_workspace, frozen_frame, slipped). Off by default: the paper trained on every
    /// interaction.
    pub exclude_flagged: bool,
    /// Train on `n` random interactions only: the snapshot's random transitions are ranked by a
    /// hash of (seed, id) and the first `n`, of both splits, are the subset, so a smaller subset
    /// lies inside a larger one (the learning curve's nested subsets). Random training-split
    /// transitions outside it are dropped; the validation set is not limited.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub random_subset: Option<u64>,
    /// The sources whose validation-split transitions make the validation set (default:
    /// `sources`): `[random]` keeps one fixed validation set while active data joins training.
    /// Validation-split transitions of other sources are dropped, never trained on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub val_sources: Option<Vec<Source>>,
    /// What the pick classes are cells of: the whole image (the paper's grid, the default) or the
    /// workspace the rope reaches in this snapshot (see [`PickGrid::Workspace`]). The region used
    /// is recorded in the manifest's `pick_region`.
    #[serde(skip_serializing_if = "PickGrid::is_image")]
    pub pick_grid: PickGrid,
}

/// What the 20×20 pick grid covers.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PickGrid {
    /// The whole image: the transitions table's own `pick_class` labels.
    #[default]
    Image,
    /// The rectangle holding the middle 99 % of the training split's picks along each axis (0.5 %
    /// cut at each end), its rows shifted by under half a cell so that the reset rope (the median
    /// row of each episode's first pick) runs along a row's centre, not a cell boundary. The pick labels are recomputed from the continuous picks;
    /// picks outside it go to its edge cells.
    Workspace,
}

impl PickGrid {
    pub fn is_image(&self) -> bool {
        *self == PickGrid::Image
    }

    pub fn as_str(self) -> &'static str {
        match self {
            PickGrid::Image => "image",
            PickGrid::Workspace => "workspace",
        }
    }
}

impl std::str::FromStr for PickGrid {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "image" => Ok(PickGrid::Image),
            "workspace" => Ok(PickGrid::Workspace),
            other => Err(format!("unknown pick grid {other:?}; use image or workspace")),
        }
    }
}

impl Default for ShardConfig {
    fn default() -> Self {
        ShardConfig {
            input_size: 64,
            samples_per_shard: 256,
            seed: 0,
            sources: vec![Source::Random, Source::Active],
            exclude_flagged: false,
            random_subset: None,
            val_sources: None,
            pick_grid: PickGrid::Image,
        }
    }
}

fn source_rank(s: Source) -> u8 {
    match s {
        Source::Random => 0,
        Source::Active => 1,
        Source::Demo => 2,
    }
}

impl ShardConfig {
    /// The same configuration with `sources` sorted and deduplicated (sources are a set).
    pub fn normalized(&self) -> ShardConfig {
        let mut c = self.clone();
        c.sources.sort_by_key(|&s| source_rank(s));
        c.sources.dedup();
        if let Some(v) = &mut c.val_sources {
            v.sort_by_key(|&s| source_rank(s));
            v.dedup();
        }
        c
    }

    /// Rejects configurations that cannot give a set.
    pub fn validate(&self) -> Result<()> {
        if self.input_size == 0 || self.input_size > 4096 {
            return Err(ShardError::BadConfig(format!(
                "input_size {} is not in 1..=4096",
                self.input_size
            )));
        }
        if self.samples_per_shard == 0 {
            return Err(ShardError::BadConfig("samples_per_shard must be at least 1".into()));
        }
        if self.sources.is_empty() {
            return Err(ShardError::BadConfig(
                "sources is empty: no transition would be used".into(),
            ));
        }
        if let Some(v) = &self.val_sources
            && let Some(s) = v.iter().find(|s| !self.sources.contains(s))
        {
            return Err(ShardError::BadConfig(format!(
                "val_sources names {}, which is not in sources",
                s.as_str()
            )));
        }
        Ok(())
    }

    /// Whether validation-split transitions of `source` make the validation set.
    pub fn validates_on(&self, source: Source) -> bool {
        self.val_sources.as_ref().unwrap_or(&self.sources).contains(&source)
    }
}
