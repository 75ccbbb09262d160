//! The random collection: the plan's chunks, `robots` at a time, each the simulator's seeded
//! robot node and the random policy writing into `<raw>/chunk-NNNNN.partial/`, renamed to
//! `chunk-NNNNN/` with its `chunk.json` when complete. A killed run redoes only the chunks that
//! were not renamed, with the same seeds, so the same logs.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use anyhow::{Context, Result, anyhow};
use ropeline_collect::{CollectConfig, RecorderConfig};
use serde::{Deserialize, Serialize};

use super::plan::Plan;
use crate::jobs::JobContext;
use crate::jobs::collect::{CollectJob, PolicyKind, RobotTarget};
use crate::simnode::SimNodeSpec;

/// Written into a complete chunk: what it holds.
pub const CHUNK_FILE: &str = "chunk.json";

/// One complete chunk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    pub index: u32,
    pub seed: u64,
    pub actions: u64,
    pub resets: u64,
    pub failed_actions: u64,
    pub robot_hours: f64,
    pub log_bytes: u64,
}

/// The whole collection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Collected {
    pub chunks: Vec<Chunk>,
    pub actions: u64,
    pub robot_hours: f64,
    pub log_bytes: u64,
}

pub fn chunk_dir(raw: &Path, index: u32) -> PathBuf {
    raw.join(format!("chunk-{index:05}"))
}

/// Collects every chunk of `plan` not yet complete under `raw`, `robots` side by side.
/// Each chunk's log rotates after `rotate_bytes` of messages.
pub fn collect_random(
    plan: &Plan,
    raw: &Path,
    robots: usize,
    rotate_bytes: u64,
    ctx: &JobContext,
) -> Result<Collected> {
    std::fs::create_dir_all(raw).with_context(|| format!("creating {}", raw.display()))?;
    let chunks = plan.chunks();
    let next = AtomicUsize::new(0);
    // One chunk's failure stops the others from starting new chunks.
    let failed = AtomicBool::new(false);
    let results: Mutex<Vec<Result<Chunk>>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..robots.clamp(1, chunks.len().max(1)) {
            scope.spawn(|| {
                while !failed.load(Ordering::SeqCst)
                    && let Some(&(index, actions)) = chunks.get(next.fetch_add(1, Ordering::SeqCst))
                {
                    let got = existing_or_collect(plan, raw, index, actions, rotate_bytes, ctx);
                    if got.is_err() {
                        failed.store(true, Ordering::SeqCst);
                    }
                    results.lock().expect("no panics hold it").push(got);
                }
            });
        }
    });
    let mut done = Vec::new();
    for r in results
        .into_inner()
        .map_err(|_| anyhow!("a collection thread panicked"))?
    {
        done.push(r?);
    }
    done.sort_by_key(|c| c.index);
    Ok(Collected {
        actions: done.iter().map(|c| c.actions).sum(),
        robot_hours: done.iter().map(|c| c.robot_hours).sum(),
        log_bytes: done.iter().map(|c| c.log_bytes).sum(),
        chunks: done,
    })
}

fn existing_or_collect(
    plan: &Plan,
    raw: &Path,
    index: u32,
    actions: u64,
    rotate_bytes: u64,
    ctx: &JobContext,
) -> Result<Chunk> {
    let dir = chunk_dir(raw, index);
    let marker = dir.join(CHUNK_FILE);
    if marker.is_file() {
        let bytes = std::fs::read(&marker).with_context(|| format!("reading {}", marker.display()))?;
        return serde_json::from_slice(&bytes).with_context(|| {
            format!(
                "reading {} (delete the chunk's folder to collect it again)",
                marker.display()
            )
        });
    }
    let partial = dir.with_extension("partial");
    if partial.exists() {
        std::fs::remove_dir_all(&partial).with_context(|| format!("removing the unfinished {}", partial.display()))?;
    }
    let seed = plan.chunk_seed(index);
    let job = chunk_job(&partial, seed, actions, plan.reset_every, rotate_bytes);
    let summary = crate::jobs::collect::run(&job).with_context(|| format!("collecting chunk {index} (seed {seed})"))?;
    if summary.stopped {
        anyhow::bail!("collection of chunk {index} was stopped by a signal; rerun to go on");
    }
    let chunk = Chunk {
        index,
        seed,
        actions: summary.actions,
        resets: summary.resets,
        failed_actions: summary.failed_actions,
        robot_hours: summary.robot_time_ns as f64 / 3.6e12,
        log_bytes: super::stage::disk_bytes(&partial),
    };
    ropeline_store::fsutil::write_atomic(&partial.join(CHUNK_FILE), &serde_json::to_vec_pretty(&chunk)?)?;
    std::fs::rename(&partial, &dir).with_context(|| format!("renaming {} into place", partial.display()))?;
    ctx.say(format!(
        "  chunk {index}: {} actions, {} resets, {:.1} robot hours, {:.0} MB",
        chunk.actions,
        chunk.resets,
        chunk.robot_hours,
        chunk.log_bytes as f64 / 1e6
    ));
    Ok(chunk)
}

fn chunk_job(dir: &Path, seed: u64, actions: u64, reset_every: u64, rotate_bytes: u64) -> CollectJob {
    let robot = "sim0";
    let mut recorder = RecorderConfig::new(dir, format!("{robot}-s{seed}"));
    recorder.rotate_bytes = Some(rotate_bytes);
    let mut config = CollectConfig::new(Vec::new(), robot, recorder);
    config.actions = actions;
    config.seed = seed;
    config.reset_every = reset_every.max(1);
    CollectJob {
        config,
        robot: RobotTarget::Spawn(SimNodeSpec::new(robot, seed)),
        policy: PolicyKind::Random,
        seed,
    }
}
