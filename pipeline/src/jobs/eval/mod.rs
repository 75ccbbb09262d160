//! The eval job: the paper's whole evaluation — every method imitates every demonstration from the
//! same seeded starts, on the main world and the generalisation worlds — and its report. The
//! protocol is `ropeline_eval::evaluate`, the report `ropeline_eval::report`; this job loads the
//! policies, starts the robots and keeps the record.

pub mod figures;
mod world;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use ropeline_eval::Shape;
use ropeline_eval::evaluate::EvalConfig;
use ropeline_eval::report::{ReportFiles, ReportInput, write_report};
use ropeline_eval::results::{EvalResults, EvalSettings, GeneralisationResult};
use ropeline_eval::saved::{self, ReportImages};
use ropeline_store::{SideFolder, Store};
use ropeline_vision::PickDecoding;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::policies::Learned;
use crate::jobs::{JobContext, JobReport};
use world::{WorldPlan, evaluate_world};

/// The paper's generalisation conditions: the same model on another rope or table.
const GENERALISATION: [(&str, &str); 3] = [("white_jute", "green"), ("black_cotton", "green"), ("red", "white")];

/// Where `ropeline eval` keeps the report's images, for `ropeline report`.
const REPORT_INPUT: &str = "report-input";

/// One evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalJob {
    /// Where the report, the demonstrations and the runs' MCAP logs go.
    pub out: PathBuf,
    pub model_dir: PathBuf,
    /// Repeats of each demonstration per method (the paper: 10).
    pub repeats: usize,
    /// Demonstrations per shape, seeds 1..=N; seeds above `TUNING_SEEDS` are held out.
    pub demos_per_shape: usize,
    /// Knot-tying trials per method (the paper: 50); 0 skips the knot.
    pub knot_trials: usize,
    pub shapes: Vec<Shape>,
    /// Methods compared, from [`METHODS`](crate::jobs::policies::METHODS).
    pub methods: Vec<String>,
    /// Ceilings measured beside them, from [`CEILINGS`](ropeline_eval::CEILINGS).
    pub ceilings: Vec<String>,
    /// How the models' pick classes become picks.
    pub decoding: PickDecoding,
    /// Other inverse models compared as methods of their own, with imitation.
    pub extra_models: Vec<(String, PathBuf)>,
    /// The spatial model of the spatial methods (default `[train.spatial] model_dir`).
    pub spatial_model_dir: Option<PathBuf>,
    /// Robot nodes (and worker threads) run side by side (default: the machine's cores).
    pub workers: Option<usize>,
    /// Largest start-state displacement between repeats, millimetres.
    pub perturb_mm: f64,
    /// Repeats per demonstration on each generalisation condition (0 skips them).
    pub generalisation_repeats: usize,
    /// Validation images embedded in the t-SNE figure.
    pub tsne_images: usize,
    /// Drop the runs an earlier evaluation kept in `out`'s journal instead of going on from them.
    pub fresh: bool,
    pub progress: bool,
}

impl EvalJob {
    /// The requested methods, then the extra models, then the ceilings.
    fn method_names(&self) -> Vec<String> {
        let mut names = self.methods.clone();
        names.extend(self.extra_models.iter().map(|(n, _)| n.clone()));
        names.extend(self.ceilings.iter().cloned());
        names
    }
}

/// The evaluation's numbers and the report written from them.
#[derive(Debug)]
pub struct Evaluated {
    pub results: EvalResults,
    pub files: ReportFiles,
    /// The record's key in the store (`_evaluations/<name>.json`).
    pub record: String,
}

impl JobReport for Evaluated {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &EvalJob, config: &Config, ctx: &JobContext) -> Result<Evaluated> {
    let started = Instant::now();
    // Opened first: an evaluation takes minutes to hours, and its record goes into the store.
    let store = open_record_store(config)?;
    let mut shapes = job.shapes.clone();
    if job.knot_trials > 0 && !shapes.contains(&Shape::OverhandKnot) {
        shapes.push(Shape::OverhandKnot);
    }
    let cfg = EvalConfig {
        repeats: job.repeats,
        knot_trials: job.knot_trials,
        start_perturbation_m: job.perturb_mm / 1000.0,
        ..EvalConfig::default()
    };
    let learned = Learned::load(
        config,
        &job.model_dir,
        &job.extra_models,
        &job.methods,
        job.spatial_model_dir.as_deref(),
    )?;
    let methods = job.method_names();
    let main = evaluate_world(
        &methods,
        &learned,
        &world_plan(job, ("red", "green"), &shapes, cfg.clone(), ctx),
    )?;
    let mut generalisation = Vec::new();
    if job.generalisation_repeats > 0 {
        let shape_only: Vec<Shape> = shapes.iter().copied().filter(|s| !s.is_knot()).collect();
        for (rope, table) in GENERALISATION {
            let world = evaluate_world(
                &methods,
                &learned,
                &world_plan(
                    job,
                    (rope, table),
                    &shape_only,
                    EvalConfig {
                        repeats: job.generalisation_repeats,
                        knot_trials: 0,
                        ..cfg.clone()
                    },
                    ctx,
                ),
            )?;
            generalisation.push(GeneralisationResult {
                condition: format!("{rope} rope on {table} table"),
                rope: rope.to_owned(),
                table: table.to_owned(),
                shapes: world.shapes,
            });
        }
    }
    let model = &learned.model;
    let results = EvalResults {
        settings: EvalSettings {
            model: figures::model_identity(&job.model_dir, model),
            snapshot: Some(model.card().shards.snapshot),
            rope: "red".into(),
            table: "green".into(),
            repeats: job.repeats,
            demos_per_shape: job.demos_per_shape,
            points: cfg.imitate.points,
            code_version: model.card().code_version.clone(),
            wall_s: started.elapsed().as_secs_f64(),
        },
        methods,
        shapes: main.shapes.clone(),
        knot: main.knot.clone(),
        generalisation,
        coupling: main.coupling,
    };
    let images = ReportImages {
        strips: figures::strips(&main, &job.methods),
        heatmaps: figures::heatmaps(model, &main.demos, &main.calibration)?,
        features: figures::validation_features(model, job.tsne_images)?,
    };
    saved::save(&job.out.join(REPORT_INPUT), &images)?;
    let files = render(&results, &images, &job.out)?;
    let record = record_in_store(&store, config, &results)?;
    for line in summary_lines(&results) {
        ctx.say(line);
    }
    ctx.say(format!(
        "report: {} ({} figures), numbers in {}",
        files.html.display(),
        files.figures.len(),
        files.json.display()
    ));
    Ok(Evaluated { results, files, record })
}

/// One world's plan: its rope and table, shapes and run sizes; the rest is the job's.
fn world_plan<'a>(
    job: &'a EvalJob,
    (rope, table): (&'a str, &'a str),
    shapes: &'a [Shape],
    cfg: EvalConfig,
    ctx: &'a JobContext,
) -> WorldPlan<'a> {
    WorldPlan {
        rope,
        table,
        shapes,
        cfg,
        out: &job.out,
        demos_per_shape: job.demos_per_shape,
        workers: job.workers,
        progress: job.progress,
        decoding: job.decoding,
        fresh: job.fresh,
        ctx,
    }
}

fn render(results: &EvalResults, images: &ReportImages, out: &Path) -> Result<ReportFiles> {
    let input = ReportInput {
        results,
        strips: &images.strips,
        heatmaps: &images.heatmaps,
        features: &images.features,
        tsne_seed: 0,
    };
    write_report(&input, out).with_context(|| format!("writing the report into {}", out.display()))
}

/// Redraws the report of a finished evaluation in `eval_dir` from its `report.json` and saved
/// images, into `out`.
pub fn redraw(eval_dir: &Path, out: &Path) -> Result<ReportFiles> {
    let path = eval_dir.join("report.json");
    let bytes = std::fs::read(&path)
        .with_context(|| format!("reading {}; run `ropeline eval` (or `make eval`) first", path.display()))?;
    let report: serde_json::Value =
        serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    let results: EvalResults = serde_json::from_value(report["results"].clone())
        .with_context(|| format!("{} holds no evaluation results", path.display()))?;
    let images = saved::load(&eval_dir.join(REPORT_INPUT))?;
    render(&results, &images, out)
}

fn open_record_store(config: &Config) -> Result<Store> {
    let root = config.store.root.as_str();
    Store::open(root).with_context(|| {
        format!("opening the store at {root} to keep the evaluation record; pass --store (the store the model was trained from)")
    })
}

/// Each evaluation is kept beside the data it measured, `<store>/_evaluations/<time>.json`, for a
/// local store and a URL store alike.
fn record_in_store(store: &Store, config: &Config, results: &EvalResults) -> Result<String> {
    let root = config.store.root.as_str();
    let stamp = time::OffsetDateTime::now_utc().unix_timestamp_nanos();
    let name = format!("eval-{stamp}-{}.json", std::process::id());
    store
        .put_side_object(SideFolder::Evaluations, &name, serde_json::to_vec_pretty(results)?)
        .with_context(|| format!("keeping the evaluation record {name} in the store at {root}"))
}

fn summary_lines(results: &EvalResults) -> Vec<String> {
    let mut out = vec![
        "final distance to the demonstration (each run's last step): TPS-RPM px | true state mm (mean ± std over runs); ceilings marked *:"
            .to_owned(),
    ];
    for shape in &results.shapes {
        let held = if shape.held_out { " (held out)" } else { "" };
        out.push(format!("  {}{held}:", shape.shape));
        for c in &shape.curves {
            let f = c.final_stat();
            let px = f.map_or("-".into(), |f| format!("{:.1} ± {:.1}", f.mean_px, f.std_px));
            let mm = f.map_or("-".into(), |f| format!("{:.1} ± {:.1}", f.mean_mm, f.std_mm));
            let n = f.map_or(0, |f| f.n);
            let (snapped, steps) = c.snap_count();
            let star = if c.ceiling { "*" } else { " " };
            out.push(format!(
                "    {star}{:<20} {px:>14} px | {mm:>14} mm  (n = {n}, snapped {snapped}/{steps})",
                c.method
            ));
        }
    }
    for k in &results.knot {
        let (lo, hi) = k.interval95();
        let star = if k.ceiling { "*" } else { " " };
        out.push(format!(
            "  knot: {star}{:<20} {}/{} (95% CI {:.2}–{:.2}; held out {}/{}; held when pulled {}/{})",
            k.method,
            k.successes,
            k.trials,
            lo,
            hi,
            k.held_out_successes,
            k.held_out_trials,
            k.pull_held,
            k.pull_checked
        ));
    }
    if let Some(c) = results.coupling {
        out.push(format!(
            "  the TPS-RPM baseline picks within one cell of the demonstrator on {}/{} demonstration steps",
            c.within_one_cell, c.steps
        ));
    }
    out
}
