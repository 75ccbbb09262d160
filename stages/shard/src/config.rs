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
}

impl Default for ShardConfig {
    fn default() -> Self {
        ShardConfig {
            input_size: 64,
            samples_per_shard: 256,
            seed: 0,
            sources: vec![Source::Random, Source::Active],
            exclude_flagged: false,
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
        Ok(())
    }
}
