//! Every knot trial's verdict, kept so that anyone can check it: the final rope state, both
//! closures' findings, and for each trial counted as tied the pull check and the rope after it.
//!
//! The records are written as one JSON array per world (`knot_trials/<condition>.json` in the
//! evaluation's output). A rope state is its segment centres in metres, table frame (x, y on the
//! table, z up), clamped end first, so a reader can close and judge it with a detector of their
//! own.
//!
//! This module does not decide anything itself: the verdict is [`crate::knot::verdict`], the pull
//! [`crate::knot::pull_check_state`].

use std::path::Path;

use ropeline_sim::{RopeState, SimConfig};
use serde::{Deserialize, Serialize};

use crate::demonstrator::{Demonstration, Shape};
use crate::evaluate::{Method, RunOutcome};
use crate::knot::{KnotVerdict, PullCheck, PullConfig, polyline, pull_check_state, verdict};
use crate::results::{KnotResult, wilson95};

/// One knot trial of one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnotTrialRecord {
    /// `<demonstration id>/<repeat>`: the same for every method (they start alike).
    pub trial: String,
    pub demo: String,
    pub repeat: usize,
    pub method: String,
    pub held_out: bool,
    /// Whether `method` is a ceiling rather than a method.
    pub ceiling: bool,
    /// Segment centres at the end of the run, metres, clamped end first (empty if the run failed).
    pub final_state: Vec<[f64; 3]>,
    /// Both closures' findings on the final state (`None` if the run failed).
    pub verdict: Option<KnotVerdict>,
    /// Counted as tied: the verdict's trefoil under both closures.
    pub tied: bool,
    /// The pull check, for a tied trial.
    pub pull: Option<PullRecord>,
    /// Why the run or its pull check could not be judged, if one could not.
    pub error: Option<String>,
}

/// What the pull check did to a tied trial's rope.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PullRecord {
    pub distance_m: f64,
    pub rope_length_m: f64,
    pub end_to_end_before_m: f64,
    pub end_to_end_after_m: f64,
    pub after: KnotVerdict,
    pub slipped: bool,
    /// The knot jammed: see [`crate::knot::PullConfig`].
    pub held: bool,
    /// Segment centres after the pull, metres, clamped end first.
    pub state_after: Vec<[f64; 3]>,
}

impl From<PullCheck> for PullRecord {
    fn from(c: PullCheck) -> Self {
        Self {
            distance_m: c.distance_m,
            rope_length_m: c.rope_length_m,
            end_to_end_before_m: c.end_to_end_before_m,
            end_to_end_after_m: c.end_to_end_after_m,
            after: c.after,
            slipped: c.slipped,
            held: c.held,
            state_after: polyline(&c.state_after),
        }
    }
}

impl KnotTrialRecord {
    /// Whether the trial is tied and its knot held when pulled.
    pub fn holds(&self) -> bool {
        self.tied && self.pull.as_ref().is_some_and(|p| p.held)
    }
}

/// Judges every knot-task trial in `outcomes` (the hand-arranged extra is not the knot task): the
/// verdict on each final state, and the pull check (in a fresh simulator of `sim`) on each tied
/// one. Plan order, one record per trial and method.
pub fn judge_knot_trials(
    methods: &[Method<'_>],
    outcomes: &[RunOutcome],
    demos: &[Demonstration],
    sim: &SimConfig,
    pull: &PullConfig,
) -> Vec<KnotTrialRecord> {
    outcomes
        .iter()
        .filter(|o| demos[o.spec.demo].shape == Shape::OverhandKnot)
        .map(|o| {
            let demo = &demos[o.spec.demo];
            let method = &methods[o.spec.method];
            let mut record = KnotTrialRecord {
                trial: format!("{}/{}", demo.id, o.spec.repeat),
                demo: demo.id.clone(),
                repeat: o.spec.repeat,
                method: method.name.clone(),
                held_out: demo.held_out(),
                ceiling: method.is_ceiling(),
                final_state: Vec::new(),
                verdict: None,
                tied: false,
                pull: None,
                error: None,
            };
            match o.result.as_ref().map(|run| run.final_state()) {
                Err(e) => record.error = Some(format!("the run failed: {e}")),
                Ok(None) => record.error = Some("the run kept no true state".into()),
                Ok(Some(state)) => judge_state(&mut record, state, sim, pull),
            }
            record
        })
        .collect()
}

fn judge_state(record: &mut KnotTrialRecord, state: &RopeState, sim: &SimConfig, pull: &PullConfig) {
    let v = verdict(state);
    record.final_state = polyline(state);
    record.verdict = Some(v);
    record.tied = v.is_tied();
    if record.tied {
        match pull_check_state(sim, state, pull) {
            Ok(check) => record.pull = Some(check.into()),
            Err(e) => record.error = Some(format!("the pull check failed in the simulator: {e}")),
        }
    }
}

/// Knot-tying success per method and ceiling from the knot trials' records
/// ([`judge_knot_trials`](crate::knot_trials::judge_knot_trials)), with the held-out
/// demonstrations' share and the pull check's pass rate.
pub fn knot_table(methods: &[Method<'_>], records: &[KnotTrialRecord]) -> Vec<KnotResult> {
    methods
        .iter()
        .map(|method| {
            let trials: Vec<&KnotTrialRecord> = records.iter().filter(|r| r.method == method.name).collect();
            let held_out: Vec<&KnotTrialRecord> = trials.iter().copied().filter(|r| r.held_out).collect();
            let tied = |rs: &[&KnotTrialRecord]| rs.iter().filter(|r| r.tied).count();
            let successes = tied(&trials);
            KnotResult {
                method: method.name.clone(),
                trials: trials.len(),
                successes,
                held_out_trials: held_out.len(),
                held_out_successes: tied(&held_out),
                ceiling: method.is_ceiling(),
                interval95: Some(wilson95(successes, trials.len()).into()),
                pull_checked: trials.iter().filter(|r| r.tied && r.pull.is_some()).count(),
                pull_held: trials.iter().filter(|r| r.holds()).count(),
            }
        })
        .filter(|k| k.trials > 0)
        .collect()
}

/// Why knot-trial records could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum KnotTrialsError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a list of knot-trial records: {source}")]
    Json {
        path: String,
        #[source]
        source: serde_json::Error,
    },
}

/// Writes the records as a JSON array (the parent folder is created).
pub fn write_knot_trials(path: &Path, records: &[KnotTrialRecord]) -> Result<(), KnotTrialsError> {
    let io = |source| KnotTrialsError::Io {
        path: path.display().to_string(),
        source,
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let json = serde_json::to_vec_pretty(records).map_err(|source| KnotTrialsError::Json {
        path: path.display().to_string(),
        source,
    })?;
    std::fs::write(path, json).map_err(io)
}

/// Reads records written by [`write_knot_trials`].
pub fn read_knot_trials(path: &Path) -> Result<Vec<KnotTrialRecord>, KnotTrialsError> {
    let bytes = std::fs::read(path).map_err(|source| KnotTrialsError::Io {
        path: path.display().to_string(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| KnotTrialsError::Json {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knot::verdict_polyline;

    fn record(tied: bool) -> KnotTrialRecord {
        let state: Vec<[f64; 3]> = (0..30).map(|i| [0.025 * f64::from(i), 0.001, 0.0065]).collect();
        KnotTrialRecord {
            trial: "sim-overhand_knot-1/0".into(),
            demo: "sim-overhand_knot-1".into(),
            repeat: 0,
            method: "oracle".into(),
            held_out: false,
            ceiling: true,
            verdict: Some(verdict_polyline(&state)),
            pull: tied.then(|| PullRecord {
                distance_m: 0.15,
                rope_length_m: 0.75,
                end_to_end_before_m: 0.2,
                end_to_end_after_m: 0.31,
                after: verdict_polyline(&state),
                slipped: false,
                held: true,
                state_after: state.clone(),
            }),
            final_state: state,
            tied,
            error: None,
        }
    }

    #[test]
    fn knot_trial_records_round_trip_and_a_bad_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("knot_trials/red-green.json");
        let records = vec![record(true), record(false)];
        write_knot_trials(&path, &records).unwrap();
        let back = read_knot_trials(&path).unwrap();
        assert_eq!(back.len(), records.len());
        // serde_json's default float parser may be one unit in the last place off; every other
        // field comes back exactly.
        let close = |a: &[[f64; 3]], b: &[[f64; 3]]| {
            a.len() == b.len()
                && a.iter()
                    .flatten()
                    .zip(b.iter().flatten())
                    .all(|(x, y)| (x - y).abs() <= 1e-15)
        };
        for (got, want) in back.iter().zip(&records) {
            assert!(close(&got.final_state, &want.final_state), "{got:?}");
            let mut same = got.clone();
            same.final_state.clone_from(&want.final_state);
            if let (Some(p), Some(w)) = (same.pull.as_mut(), want.pull.as_ref()) {
                assert!(close(&p.state_after, &w.state_after));
                p.state_after.clone_from(&w.state_after);
            }
            assert_eq!(&same, want);
        }
        assert!(records[0].holds() && !records[1].holds());

        std::fs::write(&path, b"{\"not\": \"a list\"}").unwrap();
        let err = read_knot_trials(&path).unwrap_err().to_string();
        assert!(
            err.contains("red-green.json") && err.contains("knot-trial records"),
            "{err}"
        );
    }
}
