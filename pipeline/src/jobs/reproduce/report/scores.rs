//! Each method's scores from the evaluation's `report.json`: final distances per shape (tuning
//! and held-out demonstrations pooled) and knot successes with their 95 % Wilson interval, and
//! the paper's Fig. 6 rows beside ours.

use std::path::Path;

use anyhow::{Context, Result};
use ropeline_eval::results::{EvalResults, FinalStat, wilson95};

use super::records::{FinalDistance, KnotScore, MethodScores, PaperRow};
use crate::jobs::reproduce::plan::Plan;

pub(super) fn read_eval(path: &Path) -> Result<EvalResults> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    serde_json::from_value(v["results"].clone())
        .with_context(|| format!("{} holds no evaluation results", path.display()))
}

pub(super) fn empty_scores(method: &str) -> MethodScores {
    MethodScores {
        method: method.to_owned(),
        ceiling: false,
        shapes: Vec::new(),
        knot: None,
    }
}

/// The method's final distances, pooling a shape's tuning and held-out demonstrations.
fn final_distances(eval: &EvalResults, method: &str) -> Vec<FinalDistance> {
    let mut names: Vec<&str> = Vec::new();
    for s in &eval.shapes {
        if !names.contains(&s.shape.as_str()) {
            names.push(&s.shape);
        }
    }
    names
        .into_iter()
        .map(|shape| {
            let runs = eval
                .shapes
                .iter()
                .filter(|s| s.shape == shape)
                .flat_map(|s| s.curves.iter().filter(|c| c.method == method))
                .flat_map(|c| c.runs.iter());
            let stat = FinalStat::of_runs(runs).unwrap_or(FinalStat {
                mean_px: f64::NAN,
                std_px: f64::NAN,
                mean_mm: f64::NAN,
                std_mm: f64::NAN,
                n: 0,
            });
            FinalDistance {
                shape: shape.to_owned(),
                runs: stat.n,
                mean_px: stat.mean_px,
                std_px: stat.std_px,
                mean_mm: stat.mean_mm,
                std_mm: stat.std_mm,
            }
        })
        .collect()
}

pub(super) fn scores(eval: &EvalResults, method: &str) -> MethodScores {
    let knot = eval.knot.iter().find(|k| k.method == method);
    MethodScores {
        method: method.to_owned(),
        ceiling: eval
            .shapes
            .iter()
            .flat_map(|s| &s.curves)
            .any(|c| c.method == method && c.ceiling)
            || knot.is_some_and(|k| k.ceiling),
        shapes: final_distances(eval, method),
        knot: knot.map(|k| {
            let (lo, hi) = wilson95(k.successes, k.trials);
            KnotScore {
                successes: k.successes,
                trials: k.trials,
                interval95: [lo, hi],
                pull_checked: k.pull_checked,
                pull_held: k.pull_held,
            }
        }),
    }
}

pub(super) fn paper_fig6(plan: &Plan, methods: &[MethodScores], largest_random: &str) -> Vec<PaperRow> {
    let knot = |m: &str| methods.iter().find(|s| s.method == m).and_then(|s| s.knot.clone());
    let parent = format!("random_{}", plan.active_parent);
    let (p, a) = (plan.active_parent, plan.active_actions);
    vec![
        PaperRow {
            condition: format!("{p} random, with imitation"),
            paper: Some("6/50 (30K random)".into()),
            ours: knot(&parent),
            method: parent,
        },
        PaperRow {
            condition: format!("{p} random + {a} active, with imitation"),
            paper: Some("19/50 (30K + 30K active)".into()),
            method: "inverse_model".into(),
            ours: knot("inverse_model"),
        },
        PaperRow {
            condition: format!("{p} random + {a} active, without imitation"),
            paper: Some("11/50 (30K + 30K active)".into()),
            method: "no_imitation".into(),
            ours: knot("no_imitation"),
        },
        PaperRow {
            condition: format!("{} random, with imitation", plan.random_actions),
            paper: None,
            method: largest_random.to_owned(),
            ours: knot(largest_random),
        },
    ]
}
