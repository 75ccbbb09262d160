//! Where an active round's folders are: rounds, goal buffers and round 0's model.

use std::path::{Path, PathBuf};

use anyhow::Result;
use ropeline_store::{SideFolder, StoreLayout};

use crate::config::Config;

/// Written last: a round with one is finished.
pub(super) const SUMMARY_FILE: &str = "summary.json";

/// Where rounds, goal buffers and round 0's model live.
pub(super) struct RoundLayout {
    rounds: PathBuf,
    pub(super) goals: PathBuf,
    base_model: PathBuf,
}

impl RoundLayout {
    pub(super) fn new(rounds_dir: Option<PathBuf>, base_model: &Path, config: &Config) -> Result<Self> {
        let store = StoreLayout::of(&config.store.root);
        let rounds = store.dir_or(SideFolder::Rounds, rounds_dir, "--rounds-dir")?;
        let goals = match store.local_dir(SideFolder::GoalBuffers, "--rounds-dir") {
            Ok(dir) => dir,
            // A URL store keeps its goal buffers beside the rounds the user gave a folder for.
            Err(_) => rounds.join(SideFolder::GoalBuffers.name()),
        };
        // Absolute, so the paths the round state pins hold from any working directory.
        let abs = |p: PathBuf| std::path::absolute(&p).unwrap_or(p);
        Ok(Self {
            rounds: abs(rounds),
            goals: abs(goals),
            base_model: abs(base_model.to_path_buf()),
        })
    }

    pub(super) fn round_dir(&self, k: u32) -> PathBuf {
        self.rounds.join(k.to_string())
    }

    pub(super) fn finished(&self, k: u32) -> bool {
        self.round_dir(k).join(SUMMARY_FILE).is_file()
    }

    /// The round after the highest finished one (1 when none is).
    pub(super) fn next_round(&self) -> u32 {
        let Ok(entries) = std::fs::read_dir(&self.rounds) else {
            return 1;
        };
        entries
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
            .filter(|&k| self.finished(k))
            .max()
            .map_or(1, |k| k + 1)
    }

    /// Round `k`'s parent model: round 0's for round 1, else the previous round's.
    pub(super) fn parent_model(&self, k: u32) -> PathBuf {
        match k {
            1 => self.base_model.clone(),
            _ => self.round_dir(k - 1).join("model"),
        }
    }
}
