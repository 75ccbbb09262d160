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

use crate::jobs::family::Family;
use crate::jobs::policies::SPATIAL_METHODS;
use crate::jobs::reproduce::models::{SpatialModel, TrainedModel, active_name};
use crate::jobs::reproduce::plan::Plan;
use crate::jobs::reproduce::stage::{Marker, Stages};
use records::{CurvePoint, DecodedErrorRow, FIGURE_FILE, HTML_FILE, MethodScores, Results, StageRecord};
use scores::{empty_scores, paper_fig6, read_eval, scores};

/// The run's trained models, as their stages kept them.
pub struct Models<'a> {
    pub active: &'a TrainedModel,
    pub random: &'a [TrainedModel],
    /// The spatial family's, by subset (empty without it).
    pub spatial: &'a [SpatialModel],
}

/// Builds and writes the report from the stages' results and the evaluation's `report.json`.
pub fn write(out: &Path, plan: &Plan, models: &Models, eval_dir: &Path, stages: &Stages) -> Result<ReproduceReport> {
    let Models {
        active,
        random: random_models,
        spatial: spatial_models,
    } = *models;
    let eval = read_eval(&eval_dir.join("report.json"))?;
    let methods: Vec<MethodScores> = eval.methods.iter().map(|m| scores(&eval, m)).collect();
    let by_name = |name: &str| methods.iter().find(|m| m.method == name).cloned();
    // Folders relative to `out`, so the report reads the same wherever the run lives.
    let relative_dir = |dir: &str| {
        Path::new(dir)
            .strip_prefix(out)
            .map_or_else(|_| dir.to_owned(), |p| p.display().to_string())
    };
    let relative = |m: &TrainedModel| TrainedModel {
        dir: relative_dir(&m.dir),
        ..m.clone()
    };
    let spatial_curve: Vec<SpatialModel> = spatial_models
        .iter()
        .map(|m| SpatialModel {
            dir: relative_dir(&m.dir),
            ..m.clone()
        })
        .collect();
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
        decoded_error: decoded_errors(&learning_curve, &spatial_curve),
        learning_curve,
        spatial_curve,
        methods,
    };
    let stages = stage_records(stages)?;
    let spatial_ceiling = plan.spatial.as_ref().map(|s| s.ceiling());
    let mut families = vec![goals::PAPER];
    if let Some(ceiling) = spatial_ceiling.as_deref() {
        let [with_imitation, without] = SPATIAL_METHODS;
        families.push(goals::Learned {
            with_imitation,
            without,
            ceiling,
        });
    }
    let report = ReproduceReport {
        goals: goals::goals(&results.methods, &stages, &families),
        results,
        stages,
    };
    ropeline_store::fsutil::write_atomic(&out.join(REPORT_FILE), &serde_json::to_vec_pretty(&report)?)?;
    ropeline_store::fsutil::write_atomic(&out.join(HTML_FILE), render::html(&report).as_bytes())?;
    ropeline_eval::report::learning_curve_figure(&out.join(FIGURE_FILE), &render::figure_points(&report.results))
        .with_context(|| format!("drawing {}", out.join(FIGURE_FILE).display()))?;
    Ok(report)
}

/// Both families' decoded errors, the paper family's models first.
fn decoded_errors(paper: &[CurvePoint], spatial: &[SpatialModel]) -> Vec<DecodedErrorRow> {
    let paper = paper.iter().map(|p| DecodedErrorRow {
        family: Family::Paper.name().into(),
        model: p.model.name.clone(),
        random_interactions: p.model.random_interactions,
        active_interactions: p.model.active_interactions,
        error: p.model.decoded_error,
    });
    let spatial = spatial.iter().map(|m| DecodedErrorRow {
        family: Family::Spatial.name().into(),
        model: m.name.clone(),
        random_interactions: m.random_interactions,
        active_interactions: 0,
        error: m.decoded_error,
    });
    paper.chain(spatial).collect()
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
