//! `state.json`: what an active round is pinned to and which of its steps are done.

use std::path::Path;

use anyhow::{Context, Result, bail};
use ropeline_active::PolicyStats;
use serde::{Deserialize, Serialize};

use super::options::RoundOptions;

pub const STATE_FILE: &str = "state.json";
const STATE_VERSION: u32 = 1;

/// What a round is pinned to when it starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub round: u32,
    pub options: RoundOptions,
    pub parent_model_dir: String,
    pub parent_model_id: String,
    pub snapshot_in: u64,
    pub goal_buffer_id: String,
    pub goal_buffer_dir: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collected {
    pub actions: u64,
    pub resets: u64,
    pub failed_actions: u64,
    pub dropped_actions: u64,
    pub robot_time_ns: u64,
    /// Log files, relative to the round directory.
    pub files: Vec<String>,
    pub policy: PolicyStats,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ingested {
    pub snapshot_out: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sharded {
    pub set_id: String,
    pub dir: String,
    pub snapshot: u64,
    pub train_samples: u64,
    pub val_samples: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trained {
    pub model_dir: String,
    pub model_id: String,
}

/// `state.json`: the plan and what is done. Each step's output is `Some` once it finished.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundState {
    pub version: u32,
    pub plan: Plan,
    pub collected: Option<Collected>,
    pub ingested: Option<Ingested>,
    pub sharded: Option<Sharded>,
    pub trained: Option<Trained>,
}

impl RoundState {
    /// A fresh state: `plan` pinned, no step done.
    pub fn new(plan: Plan) -> Self {
        Self {
            version: STATE_VERSION,
            plan,
            collected: None,
            ingested: None,
            sharded: None,
            trained: None,
        }
    }

    pub fn load(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join(STATE_FILE);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let state: RoundState = serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "{} is not a round state; remove the round's folder to start it again",
                path.display()
            )
        })?;
        if state.version != STATE_VERSION {
            bail!(
                "{} has version {}, this ropeline writes {STATE_VERSION}",
                path.display(),
                state.version
            );
        }
        Ok(Some(state))
    }

    pub fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        ropeline_store::fsutil::write_atomic(&dir.join(STATE_FILE), &serde_json::to_vec_pretty(self)?)?;
        Ok(())
    }

    pub fn next_step(&self) -> &'static str {
        match (&self.collected, &self.ingested, &self.sharded, &self.trained) {
            (None, ..) => "collecting",
            (_, None, ..) => "ingesting",
            (_, _, None, _) => "building shards",
            (_, _, _, None) => "training",
            _ => "summarising",
        }
    }
}

/// Runs a step unless the state records it as done; records its output when it finishes.
pub fn step<T: Clone>(
    state: &mut RoundState,
    dir: &Path,
    slot: impl Fn(&mut RoundState) -> &mut Option<T>,
    work: impl FnOnce(&RoundState) -> Result<T>,
) -> Result<T> {
    if let Some(done) = slot(state).clone() {
        return Ok(done);
    }
    let out = work(state)?;
    *slot(state) = Some(out.clone());
    state.save(dir)?;
    Ok(out)
}
