//! Which rows an export holds and in what order: the snapshot's episodes (one LeRobot episode
//! each: one collection run between resets, as ingest cut it) with their transitions by step,
//! and the task of each episode. Reads the small columns of `episodes` and `transitions` only;
//! images are the frames pass's (`frames.rs`).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use arrow::array::{
    BooleanArray, Float32Array, Float64Array, Int64Array, StringArray, UInt8Array, UInt16Array, UInt32Array,
};
use ropeline_schemas::Table;
use ropeline_schemas::rows::column;
use ropeline_schemas::tables::TRANSITION_QUALITY_FLAGS;
use ropeline_store::{ScanOptions, Snapshot};

use crate::error::{self, ExportError, Result};

/// One exported frame: a transition, seen from its before image.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Step {
    pub(crate) transition_id: String,
    pub(crate) before_frame_id: String,
    pub(crate) step: u32,
    /// pick x px, pick y px, θ rad, l m.
    pub(crate) action: [f32; 4],
    pub(crate) pick_class: i64,
    pub(crate) theta_bin: i64,
    pub(crate) length_bin: i64,
    /// In the order of [`TRANSITION_QUALITY_FLAGS`].
    pub(crate) flags: [bool; 5],
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PlannedEpisode {
    pub(crate) episode_id: String,
    pub(crate) round: u32,
    pub(crate) split: String,
    pub(crate) task_index: usize,
    /// Global index of the episode's first frame.
    pub(crate) from: u64,
    pub(crate) steps: Vec<Step>,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Plan {
    pub(crate) episodes: Vec<PlannedEpisode>,
    /// Task strings by task index.
    pub(crate) tasks: Vec<String>,
    /// `(split, first episode index, end)`: contiguous, in episode order.
    pub(crate) splits: Vec<(String, usize, usize)>,
    pub(crate) robot_type: String,
    pub(crate) total_frames: u64,
    /// Episodes of the snapshot without a transition (a reset right after a reset): not exported.
    pub(crate) empty_episodes: usize,
}

/// The task string of an episode: what the robot was doing in that collection run.
pub(crate) fn task_of(source: &str, round: u32) -> String {
    match (source, round) {
        ("demo", _) => "demonstration".to_owned(),
        (_, 0) => "random collection".to_owned(),
        (_, k) => format!("active round {k}"),
    }
}

struct EpisodeMeta {
    episode_id: String,
    round: u32,
    source: String,
    split: String,
    started_at_ns: i64,
    robot: String,
}

fn scan_options(columns: &[&str]) -> ScanOptions {
    ScanOptions {
        columns: Some(columns.iter().map(|s| s.to_string()).collect()),
        batch_size: 8192,
    }
}

fn read_episodes(snap: &Snapshot<'_>) -> Result<Vec<EpisodeMeta>> {
    let err = error::column("episodes");
    let opts = scan_options(&["episode_id", "round", "source", "split", "started_at_ns", "robot"]);
    let mut out = Vec::new();
    for batches in snap.scan(Table::Episodes, &opts) {
        for b in batches? {
            let id = column::<StringArray>(&b, "episode_id").map_err(&err)?;
            let round = column::<UInt32Array>(&b, "round").map_err(&err)?;
            let source = column::<StringArray>(&b, "source").map_err(&err)?;
            let split = column::<StringArray>(&b, "split").map_err(&err)?;
            let started = column::<Int64Array>(&b, "started_at_ns").map_err(&err)?;
            let robot = column::<StringArray>(&b, "robot").map_err(&err)?;
            for i in 0..b.num_rows() {
                out.push(EpisodeMeta {
                    episode_id: id.value(i).to_owned(),
                    round: round.value(i),
                    source: source.value(i).to_owned(),
                    split: split.value(i).to_owned(),
                    started_at_ns: started.value(i),
                    robot: robot.value(i).to_owned(),
                });
            }
        }
    }
    Ok(out)
}

/// Transitions by episode id, each with its episode id kept for errors.
fn read_transitions(snap: &Snapshot<'_>) -> Result<HashMap<String, Vec<Step>>> {
    let err = error::column("transitions");
    let mut cols = vec![
        "transition_id",
        "episode_id",
        "step",
        "before_frame_id",
        "pick_px_x",
        "pick_px_y",
        "theta_rad",
        "length_m",
        "pick_class",
        "theta_bin",
        "length_bin",
    ];
    cols.extend(TRANSITION_QUALITY_FLAGS);
    let opts = scan_options(&cols);
    let mut out: HashMap<String, Vec<Step>> = HashMap::new();
    for batches in snap.scan(Table::Transitions, &opts) {
        for b in batches? {
            let tid = column::<StringArray>(&b, "transition_id").map_err(&err)?;
            let eid = column::<StringArray>(&b, "episode_id").map_err(&err)?;
            let step = column::<UInt32Array>(&b, "step").map_err(&err)?;
            let before = column::<StringArray>(&b, "before_frame_id").map_err(&err)?;
            let px = column::<Float32Array>(&b, "pick_px_x").map_err(&err)?;
            let py = column::<Float32Array>(&b, "pick_px_y").map_err(&err)?;
            let theta = column::<Float64Array>(&b, "theta_rad").map_err(&err)?;
            let length = column::<Float64Array>(&b, "length_m").map_err(&err)?;
            let pick = column::<UInt16Array>(&b, "pick_class").map_err(&err)?;
            let tbin = column::<UInt8Array>(&b, "theta_bin").map_err(&err)?;
            let lbin = column::<UInt8Array>(&b, "length_bin").map_err(&err)?;
            let flags = TRANSITION_QUALITY_FLAGS
                .iter()
                .map(|f| column::<BooleanArray>(&b, f).map_err(&err))
                .collect::<Result<Vec<_>>>()?;
            for i in 0..b.num_rows() {
                let mut f = [false; 5];
                for (slot, col) in f.iter_mut().zip(&flags) {
                    *slot = col.value(i);
                }
                out.entry(eid.value(i).to_owned()).or_default().push(Step {
                    transition_id: tid.value(i).to_owned(),
                    before_frame_id: before.value(i).to_owned(),
                    step: step.value(i),
                    action: [px.value(i), py.value(i), theta.value(i) as f32, length.value(i) as f32],
                    pick_class: i64::from(pick.value(i)),
                    theta_bin: i64::from(tbin.value(i)),
                    length_bin: i64::from(lbin.value(i)),
                    flags: f,
                });
            }
        }
    }
    Ok(out)
}

/// Orders a split for the export: train first, then val, then any other, by name.
fn split_rank(split: &str) -> (u8, &str) {
    match split {
        "train" => (0, ""),
        "val" => (1, ""),
        other => (2, other),
    }
}

/// The export's rows of `snap`: episodes ordered by split (so LeRobot's `splits` can name each
/// as a range), then round, start time and id; transitions by step within each.
pub(crate) fn plan(snap: &Snapshot<'_>) -> Result<Plan> {
    let mut episodes = read_episodes(snap)?;
    let mut transitions = read_transitions(snap)?;
    episodes.sort_by(|a, b| {
        (split_rank(&a.split), a.round, a.started_at_ns, &a.episode_id).cmp(&(
            split_rank(&b.split),
            b.round,
            b.started_at_ns,
            &b.episode_id,
        ))
    });
    let tasks: Vec<String> = {
        let by_round: BTreeSet<(u32, String)> = episodes
            .iter()
            .map(|e| (e.round, task_of(&e.source, e.round)))
            .collect();
        let mut seen = BTreeSet::new();
        by_round
            .into_iter()
            .map(|(_, t)| t)
            .filter(|t| seen.insert(t.clone()))
            .collect()
    };
    let task_index: HashMap<&str, usize> = tasks.iter().enumerate().map(|(i, t)| (t.as_str(), i)).collect();
    let mut robots = BTreeSet::new();
    let mut out = Vec::new();
    let mut empty = 0;
    let mut next = 0u64;
    for e in episodes {
        let Some(mut steps) = transitions.remove(&e.episode_id) else {
            empty += 1;
            continue;
        };
        steps.sort_by_key(|s| s.step);
        if let Some(w) = steps.windows(2).find(|w| w[0].step == w[1].step) {
            return Err(ExportError::DuplicateStep {
                episode: e.episode_id,
                step: w[0].step,
                first: w[0].transition_id.clone(),
                second: w[1].transition_id.clone(),
            });
        }
        robots.insert(e.robot.clone());
        let task = task_of(&e.source, e.round);
        let from = next;
        next += steps.len() as u64;
        out.push(PlannedEpisode {
            task_index: task_index.get(task.as_str()).copied().unwrap_or(0),
            episode_id: e.episode_id,
            round: e.round,
            split: e.split,
            from,
            steps,
        });
    }
    // Whatever is left names an episode the snapshot lacks.
    let orphans: BTreeMap<&String, &Vec<Step>> = transitions.iter().collect();
    if let Some((episode, steps)) = orphans.into_iter().next() {
        return Err(ExportError::OrphanTransition {
            snapshot: snap.id(),
            transition: steps.first().map(|s| s.transition_id.clone()).unwrap_or_default(),
            episode: episode.clone(),
        });
    }
    let mut splits: Vec<(String, usize, usize)> = Vec::new();
    for (i, e) in out.iter().enumerate() {
        match splits.last_mut() {
            Some((name, _, end)) if *name == e.split => *end = i + 1,
            _ => splits.push((e.split.clone(), i, i + 1)),
        }
    }
    Ok(Plan {
        episodes: out,
        tasks,
        splits,
        robot_type: robots.into_iter().collect::<Vec<_>>().join(","),
        total_frames: next,
        empty_episodes: empty,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tasks_name_the_collection_run() {
        assert_eq!(task_of("random", 0), "random collection");
        assert_eq!(task_of("active", 3), "active round 3");
        assert_eq!(task_of("demo", 0), "demonstration");
    }

    #[test]
    fn splits_order_train_then_val_then_others() {
        let mut v = vec!["val", "x", "train", "val", "a"];
        v.sort_by_key(|s| split_rank(s));
        assert_eq!(v, ["train", "val", "val", "a", "x"]);
    }
}
