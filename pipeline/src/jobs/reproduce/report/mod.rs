//! The run's report: the learning curve (validation accuracy and imitation distances against data
//! size), the paper's Fig. 6 beside ours, random against active collection at equal size, and each
//! stage's wall time and data volume. `results` depends only on what the stages computed, so an
//! interrupted and resumed run reports the same results as an uninterrupted one; `stages` holds the
//! wall times.
//!
//! [`records`] is what `report.json` holds; [`scores`] reads each method's scores from the
//! evaluation, [`comparison`] compares random with active collection, [`goals`] decides the run's
//! goals, and [`render`] writes the page and the lines a person reads.

use std::path::Path;

use anyhow::{Context, Result};

mod comparison;
mod goals;
mod records;
mod render;
mod scores;
#[cfg(test)]
mod tests;

pub use records::{REPORT_FILE, ReproduceReport};
pub use render::lines;

use crate::jobs::reproduce::models::{TrainedModel, active_name};
use crate::jobs::reproduce::plan::Plan;
use crate::jobs::reproduce::stage::{Marker, Stages};
use records::{CurvePoint, FIGURE_FILE, HTML_FILE, MethodScores, Results, StageRecord};
use scores::{empty_scores, paper_fig6, read_eval, scores};

/// Builds and writes the report from the stages' results and the evaluation's `report.json`.
pub fn write(
    out: &Path,
    plan: &Plan,
    active: &TrainedModel,
    random_models: &[TrainedModel],
    eval_dir: &Path,
    stages: &Stages,
) -> Result<ReproduceReport> {
    let eval = read_eval(&eval_dir.join("report.json"))?;
    let methods: Vec<MethodScores> = eval.methods.iter().map(|m| scores(&eval, m)).collect();
    let by_name = |name: &str| methods.iter().find(|m| m.method == name).cloned();
    // Folders relative to `out`, so the report reads the same wherever the run lives.
    let relative = |m: &TrainedModel| TrainedModel {
        dir: Path::new(&m.dir)
            .strip_prefix(out)
            .map_or_else(|_| m.dir.clone(), |p| p.display().to_string()),
        ..m.clone()
    };
    let mut learning_curve: Vec<CurvePoint> = random_models
        .iter()
        .map(|m| CurvePoint {
            model: relative(m),
            scores: by_name(&m.name).unwrap_or_else(|| empty_scores(&m.name)),
        })
        .collect();
    learning_curve.push(CurvePoint {
        model: relative(active),
        scores: by_name("inverse_model").unwrap_or_else(|| empty_scores("inverse_model")),
    });
    let largest = random_models.last().map(|m| m.name.clone()).unwrap_or_default();
    let results = Results {
        plan: plan.clone(),
        paper_fig6: paper_fig6(plan, &methods, &largest),
        random_vs_active: comparison::compare(&methods, &largest, "inverse_model", &active_name(plan)),
        learning_curve,
        methods,
    };
    let stages = stage_records(stages)?;
    let report = ReproduceReport {
        goals: goals::goals(&results.methods, &stages),
        results,
        stages,
    };
    ropeline_store::fsutil::write_atomic(&out.join(REPORT_FILE), &serde_json::to_vec_pretty(&report)?)?;
    ropeline_store::fsutil::write_atomic(&out.join(HTML_FILE), render::html(&report).as_bytes())?;
    ropeline_eval::report::learning_curve_figure(&out.join(FIGURE_FILE), &render::figure_points(&report.results))
        .with_context(|| format!("drawing {}", out.join(FIGURE_FILE).display()))?;
    Ok(report)
}

fn stage_records(stages: &Stages) -> Result<Vec<StageRecord>> {
    let mut out = Vec::new();
    for name in stages.names() {
        if let Some(m) = stages.finished::<serde_json::Value>(name)? {
            let Marker {
                stage,
                wall_s,
                since_first_start_s,
                bytes,
                ..
            } = m;
            out.push(StageRecord {
                stage,
                wall_s,
                since_first_start_s,
                bytes,
            });
        }
    }
    Ok(out)
}
