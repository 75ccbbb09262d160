//! The reproduce job (`ropeline reproduce`, `make reproduce`): the paper's experiment at its scale
//! (Nair et al. 2017, Section VI and Fig. 6), or divided by `scale`, as one job of stages:
//!
//! 1. `collect-random`: the plan's random actions, in seeded chunks, `robots` robots side by side;
//! 2. `ingest-random`: the chunks into one store (`<out>/store`), raw logs removed afterwards with
//!    `remove_raw` once ingest has taken them without damage;
//! 3. `train-random-<n>`: a model on each nested random subset (`ShardConfig::random_subset`), one
//!    recipe, validated on one fixed set (the random validation episodes); with the spatial family,
//!    `train-spatial-<n>` then trains a spatial model on each of the same subsets, validated on the
//!    same episodes;
//! 4. `active-round`: from the `active_parent` subset's model, actions toward a goal buffer,
//!    collected, ingested (round 1) and a model trained from scratch on that subset plus them;
//! 5. `eval`: every model in one evaluation (the active model as `inverse_model` and
//!    `no_imitation`, as in the paper's Fig. 6; the random models beside it; the largest spatial
//!    model as `spatial_model` and `spatial_no_imitation`; the baselines and ceilings), in
//!    `<out>/eval`;
//! 6. the report: `<out>/report.json`, `report.html` and `learning_curve.png`, written from the
//!    stages' kept results on every run (the same bytes each time).
//!
//! Each stage's result is kept in `<out>/stages/<name>.json`, written when the stage finishes; a
//! rerun reads it and does not redo the stage, so a finished run changes nothing, and a killed one
//! goes on at its first unfinished stage, which itself resumes what its jobs resume (collection
//! chunk by chunk, ingest file by file, training from its checkpoint, the round step by step).
//! The plan (`<out>/plan.json`) pins every size; another scale or seed on the same `out` is refused.

mod collect;
mod models;
pub mod plan;
mod report;
mod stage;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use ropeline_schemas::Source;
use ropeline_store::{SideFolder, StoreLayout};
use serde::{Deserialize, Serialize};

use crate::Outcome;
use crate::config::{Config, TrainKnobs, TrainOverrides};
use crate::jobs::active::{ActiveRoundJob, GoalsFrom, RoundOptions, Target, TrainMode, TrainOptions};
use crate::jobs::eval::EvalJob;
use crate::jobs::ingest::IngestJob;
use crate::jobs::train::TrainJob;
use crate::jobs::train_spatial::SpatialTrainJob;
use crate::jobs::{self, JobContext, JobReport};
pub use models::{ActionError, SpatialModel, TrainedModel};
use models::{CAMERA_SIDE_PX, active_name, spatial_model, trained_model};
pub use plan::{Plan, SpatialPlan};
pub use report::{REPORT_FILE, ReproduceReport};
use stage::{Stages, disk_bytes};

/// One run to do or go on with.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceJob {
    pub out: PathBuf,
    pub plan: Plan,
    /// Robots collecting side by side (and evaluation workers).
    pub robots: usize,
    /// Delete each chunk's raw logs once ingest has taken them without damage.
    pub remove_raw: bool,
    /// Stop after this stage (`collect-random`, `ingest-random`, `train`, `active-round`, `eval`).
    pub until: Option<String>,
    pub progress: bool,
}

/// What the run has produced so far.
#[derive(Debug)]
pub struct Reproduced {
    /// `None` when it stopped at `until` before the report.
    pub report: Option<PathBuf>,
    pub damaged_input: bool,
}

impl JobReport for Reproduced {
    fn outcome(&self) -> Outcome {
        if self.damaged_input {
            Outcome::ProblemsFound
        } else {
            Outcome::Success
        }
    }
}

/// The stages a user may stop after.
pub const UNTIL: [&str; 5] = ["collect-random", "ingest-random", "train", "active-round", "eval"];

/// The ingest stage's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ingested {
    pub snapshot: u64,
    pub transitions: u64,
    pub damaged_files: u64,
    pub raw_removed: bool,
}

/// The store (and side folders) of a run in `out`.
pub fn store_root(out: &Path) -> PathBuf {
    out.join("store")
}

/// Bytes of the run's store on disk, less its job locks: the lock this run holds says who is
/// running, not what the stage made.
fn store_bytes(out: &Path) -> u64 {
    let store = store_root(out);
    let locks = StoreLayout::of(&store.display().to_string()).local_folder(SideFolder::Locks);
    disk_bytes(&store).saturating_sub(locks.map_or(0, |l| disk_bytes(&l)))
}

/// The configuration the run's own lock and log are taken under: the user's, with the run's store,
/// so two runs on one `out` never overlap and runs on different ones may.
pub fn lock_config(user: &Config, out: &Path) -> Config {
    let mut config = user.clone();
    config.store.root = store_root(out).display().to_string();
    config
}

/// The configuration the run's jobs see: the user's, with the run's store, validation share and
/// training recipe.
fn run_config(user: &Config, out: &Path, plan: &Plan) -> Config {
    let mut config = lock_config(user, out);
    config.ingest.val_per_mille = plan.val_per_mille;
    config.shard.val_sources = Some(vec![Source::Random]);
    config
}

fn knobs(plan: &Plan) -> TrainKnobs {
    TrainKnobs {
        model: Some(plan.train_preset.clone()),
        max_epochs: plan.max_epochs,
        ..TrainKnobs::default()
    }
}

pub fn run(job: &ReproduceJob, user: &Config, ctx: &JobContext) -> Result<Reproduced> {
    if let Some(u) = &job.until
        && !UNTIL.contains(&u.as_str())
    {
        bail!("--until {u}: use one of {}", UNTIL.join(", "));
    }
    pin_plan(&job.out, &job.plan)?;
    let plan = &job.plan;
    let config = run_config(user, &job.out, plan);
    let stop_after = |name: &str| job.until.as_deref() == Some(name);
    let total = 2 + plan.subsets.len() * plan.families().len() + 2;
    let mut stages = Stages::new(&job.out, total);
    let raw = job.out.join("raw").join("random");

    let collected = stages.run(
        ctx,
        "collect-random",
        || collect::collect_random(plan, &raw, job.robots, config.collect.rotate_bytes(), ctx),
        |c| c.log_bytes,
    )?;
    ctx.say(format!(
        "  {} random actions in {} chunks, {:.0} robot hours",
        collected.actions,
        collected.chunks.len(),
        collected.robot_hours
    ));
    if stop_after("collect-random") {
        return Ok(stopped());
    }
    let ingested = stages.run(
        ctx,
        "ingest-random",
        || ingest_random(job, &raw, &collected, &config, ctx),
        |_| store_bytes(&job.out),
    )?;
    if stop_after("ingest-random") {
        return Ok(stopped_with(&ingested));
    }
    let mut random_models = Vec::new();
    for &n in &plan.subsets {
        let name = format!("train-random-{n}");
        let model = stages.run(
            ctx,
            &name,
            || train_subset(job, &config, ingested.snapshot, n, ctx),
            |m| disk_bytes(Path::new(&m.dir)),
        )?;
        random_models.push(model);
    }
    let mut spatial_models = Vec::new();
    for &n in plan.spatial.as_ref().map_or(&[][..], |_| plan.subsets.as_slice()) {
        let model = stages.run(
            ctx,
            &format!("train-spatial-{n}"),
            || train_spatial_subset(job, &config, ingested.snapshot, n, ctx),
            |m| disk_bytes(Path::new(&m.dir)),
        )?;
        spatial_models.push(model);
    }
    if stop_after("train") {
        return Ok(stopped_with(&ingested));
    }
    let active = stages.run(
        ctx,
        "active-round",
        || active_round(job, &config, ctx),
        |m| disk_bytes(Path::new(&m.dir).parent().unwrap_or(Path::new(&m.dir))),
    )?;
    if stop_after("active-round") {
        return Ok(stopped_with(&ingested));
    }
    let eval_dir = job.out.join("eval");
    stages.run(
        ctx,
        "eval",
        || {
            evaluate(
                job,
                &config,
                &active,
                &random_models,
                spatial_models.last(),
                &eval_dir,
                ctx,
            )
        },
        |_| disk_bytes(&eval_dir),
    )?;
    if stop_after("eval") {
        return Ok(stopped_with(&ingested));
    }
    // Not a stage: written from the stages' kept results every time, the same bytes each time.
    let models = report::Models {
        active: &active,
        random: &random_models,
        spatial: &spatial_models,
    };
    let written = report::write(&job.out, plan, &models, &eval_dir, &stages)?;
    for line in report::lines(&written) {
        ctx.say(line);
    }
    Ok(Reproduced {
        report: Some(job.out.join(REPORT_FILE)),
        damaged_input: ingested.damaged_files > 0,
    })
}

fn stopped() -> Reproduced {
    Reproduced {
        report: None,
        damaged_input: false,
    }
}

fn stopped_with(ingested: &Ingested) -> Reproduced {
    Reproduced {
        report: None,
        damaged_input: ingested.damaged_files > 0,
    }
}

/// Writes `<out>/plan.json` the first time; refuses another plan later.
fn pin_plan(out: &Path, plan: &Plan) -> Result<()> {
    let path = out.join("plan.json");
    match std::fs::read(&path) {
        Ok(bytes) => {
            let pinned: Plan = serde_json::from_slice(&bytes).with_context(|| format!("reading {}", path.display()))?;
            if &pinned != plan {
                bail!(
                    "{} holds a run with another plan (scale {}, seed {}; this one: scale {}, seed {}); give another \
                     OUT, or delete that one to start again",
                    out.display(),
                    pinned.scale,
                    pinned.seed,
                    plan.scale,
                    plan.seed
                );
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
            ropeline_store::fsutil::write_atomic(&path, &serde_json::to_vec_pretty(plan)?)
                .with_context(|| format!("writing {}", path.display()))?;
            Ok(())
        }
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// Ingests the chunks whose logs are still there (every chunk, the first time), then removes them
/// when asked and ingest took them without damage.
fn ingest_random(
    job: &ReproduceJob,
    raw: &Path,
    collected: &collect::Collected,
    config: &Config,
    ctx: &JobContext,
) -> Result<Ingested> {
    let dirs: Vec<PathBuf> = collected
        .chunks
        .iter()
        .map(|c| collect::chunk_dir(raw, c.index))
        .filter(|d| has_logs(d))
        .collect();
    let ingest = IngestJob {
        inputs: dirs.iter().map(|d| d.display().to_string()).collect(),
        force: false,
        report: Some(job.out.join("stages").join("ingest-random-report.json")),
        progress: job.progress,
        partition: None,
        ros2: Default::default(),
    };
    let out = jobs::run_within(ctx, "ingest", config, jobs::RunOptions::default(), |c| {
        jobs::ingest::run(&ingest, config, c)
    })?
    .report;
    let damaged = out.report.any_damage();
    if job.remove_raw && !damaged {
        for d in &dirs {
            remove_logs(d)?;
        }
        ctx.say(format!(
            "  removed the raw logs of {} chunks (ingested without damage)",
            dirs.len()
        ));
    } else if job.remove_raw {
        ctx.say("  kept the raw logs: ingest found damage (see its report)");
    }
    let store = jobs::open_store(&config.store.root)?;
    let snapshot = store.latest_snapshot()?;
    Ok(Ingested {
        snapshot: snapshot.id().0,
        transitions: snapshot.manifest().rows_of(ropeline_schemas::Table::Transitions),
        damaged_files: out.report.totals.damaged + out.report.totals.failed,
        raw_removed: job.remove_raw && !damaged,
    })
}

fn has_logs(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .any(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        })
        .unwrap_or(false)
}

fn remove_logs(dir: &Path) -> Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        let path = entry?.path();
        if path.extension().is_some_and(|x| x == "mcap") {
            std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
        }
    }
    Ok(())
}

fn model_dir(out: &Path, name: &str) -> PathBuf {
    out.join("models").join(name)
}

fn train_subset(job: &ReproduceJob, config: &Config, snapshot: u64, n: u64, ctx: &JobContext) -> Result<TrainedModel> {
    let mut config = config.clone();
    config.shard.random_subset = Some(n);
    let name = format!("random_{n}");
    let train = TrainJob {
        model_dir: model_dir(&job.out, &name),
        train: config.train.train_config(&TrainOverrides {
            knobs: knobs(&job.plan),
            ..TrainOverrides::default()
        })?,
        shard_dir: None,
        snapshot: Some(snapshot),
        max_minutes: None,
        baseline: true,
    };
    let trained = jobs::run_within(ctx, "train", &config, jobs::RunOptions::default(), |c| {
        jobs::train::run(&train, &config, c)
    })?
    .report;
    Ok(trained_model(name, &trained.model_dir, &trained.card, n, 0))
}

fn train_spatial_subset(
    job: &ReproduceJob,
    config: &Config,
    snapshot: u64,
    n: u64,
    ctx: &JobContext,
) -> Result<SpatialModel> {
    let Some(spatial) = &job.plan.spatial else {
        bail!("the plan has no spatial family (a bug: its stages run only with one)");
    };
    let mut config = config.clone();
    config.shard.random_subset = Some(n);
    config.train.spatial.input_size = spatial.input_size;
    let knobs = TrainKnobs {
        max_epochs: Some(spatial.max_epochs),
        ..TrainKnobs::default()
    };
    let mut train = config.train.spatial.train_config(&knobs, config.train.seed)?;
    train.model.theta_bins = spatial.theta_bins;
    train.model.length_bins = spatial.length_bins;
    // Every validation pair, as the paper family's card measures, so both families' errors are
    // over the same pairs (less the spatial family's unmoved ones, which it counts).
    train.val_pairs = 0;
    train.checkpoint_every_steps = config.train.checkpoint_every_steps;
    let name = format!("spatial_random_{n}");
    let train = SpatialTrainJob {
        model_dir: model_dir(&job.out, &name),
        train,
        shard_dir: None,
        snapshot: Some(snapshot),
        max_minutes: None,
    };
    let trained = jobs::run_within(ctx, "train", &config, jobs::RunOptions::default(), |c| {
        jobs::train_spatial::run(&train, &config, c)
    })?
    .report;
    Ok(spatial_model(name, &trained.model_dir, &trained.card, n))
}

fn active_round(job: &ReproduceJob, config: &Config, ctx: &JobContext) -> Result<TrainedModel> {
    let plan = &job.plan;
    let mut config = config.clone();
    config.shard.random_subset = Some(plan.active_parent);
    let round = ActiveRoundJob {
        round: Some(1),
        rounds_dir: None,
        base_model: model_dir(&job.out, &format!("random_{}", plan.active_parent)),
        options: RoundOptions {
            seed: plan.seed,
            actions: plan.active_actions,
            reset_every: plan.reset_every,
            actions_per_goal: 1,
            robot: "sim0".into(),
            target: Target::Simulator {
                rope: "red".into(),
                table: "green".into(),
                width: CAMERA_SIDE_PX,
                height: CAMERA_SIDE_PX,
            },
            goals: GoalsFrom::Simulator {
                count: plan.goal_count,
                seed: plan.seed,
            },
            train: TrainOptions {
                mode: TrainMode::Retrain,
                knobs: knobs(plan),
                no_baseline: false,
            },
        },
        progress: job.progress,
    };
    let done = jobs::run_within(ctx, "active-round", &config, jobs::RunOptions::default(), |c| {
        jobs::active::run(&round, &config, c)
    })?
    .report;
    let dir = done.dir.join("model");
    let card = ropeline_train::checkpoint::ModelDir::open(&dir)
        .and_then(|d| d.load_card())
        .with_context(|| format!("reading the active model's card in {}", dir.display()))?;
    Ok(trained_model(
        active_name(plan),
        &dir,
        &card,
        plan.active_parent,
        plan.active_actions,
    ))
}

/// What the evaluation stage keeps: where its report is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluated {
    pub report: String,
    pub wall_s: f64,
}

fn evaluate(
    job: &ReproduceJob,
    config: &Config,
    active: &TrainedModel,
    random_models: &[TrainedModel],
    spatial: Option<&SpatialModel>,
    eval_dir: &Path,
    ctx: &JobContext,
) -> Result<Evaluated> {
    let e = &job.plan.eval;
    let mut methods: Vec<String> = jobs::policies::METHODS.iter().map(|m| m.to_string()).collect();
    if spatial.is_some() {
        methods.extend(jobs::policies::SPATIAL_METHODS.iter().map(|m| m.to_string()));
    }
    let eval = EvalJob {
        out: eval_dir.to_path_buf(),
        model_dir: PathBuf::from(&active.dir),
        repeats: e.repeats,
        demos_per_shape: e.demos_per_shape,
        knot_trials: e.knot_trials,
        shapes: e
            .shapes
            .iter()
            .map(|s| jobs::demo::parse_shape(s))
            .collect::<Result<_>>()?,
        methods,
        ceilings: e.ceilings.clone(),
        decoding: ropeline_vision::PickDecoding::OnRope,
        extra_models: random_models
            .iter()
            .map(|m| (m.name.clone(), PathBuf::from(&m.dir)))
            .collect(),
        spatial_model_dir: spatial.map(|m| PathBuf::from(&m.dir)),
        workers: Some(job.robots.max(1)),
        perturb_mm: 5.0,
        generalisation_repeats: e.generalisation_repeats,
        tsne_images: 300 / job.plan.scale.clamp(1, 300) as usize,
        // Interrupted, the evaluation goes on from the runs its journal kept.
        fresh: false,
        progress: job.progress,
    };
    let done = jobs::eval::run(&eval, config, ctx)?;
    Ok(Evaluated {
        report: done.files.json.display().to_string(),
        wall_s: done.results.settings.wall_s,
    })
}
