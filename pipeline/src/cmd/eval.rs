//! `ropeline eval` (the paper's whole evaluation and its report), `ropeline imitate` (one
//! demonstration, one policy) and `ropeline demo` (the scripted demonstrator's demonstrations as
//! image folders). Wiring only: the protocol is `ropeline_eval::evaluate`, the report
//! `ropeline_eval::report`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressStyle};
use ropeline_collect::RecorderConfig;
use ropeline_eval::evaluate::{self, EvalConfig, Method, RunOutcome};
use ropeline_eval::imitate::{GoalMode, RobotClient};
use ropeline_eval::report::{ReportInput, write_report};
use ropeline_eval::results::{
    EvalResults, EvalSettings, ExecutionStrip, FeatureSample, GeneralisationResult, PickHeatmap, ShapeResult,
};
use ropeline_eval::saved::{self, ReportImages};
use ropeline_eval::{DemoConfig, Demonstration, Shape, demonstrate, save_demo_folder};
use ropeline_index::baselines::{NearestNeighbourPolicy, TpsRpmPolicy};
use ropeline_index::{Filter, KnnIndex};
use ropeline_schemas::policy::{Observation, Policy};
use ropeline_schemas::{CameraCalibration, Split};
use ropeline_shard::{ReadOptions, ShardSet};
use ropeline_sim::{RopePreset, SimConfig, TablePreset};
use ropeline_store::{SnapshotId, Store};
use ropeline_train::InverseModel;

use crate::Outcome;
use crate::config::Config;
use crate::simnode::{self, SimNode, SimNodeSpec};

/// The four methods of the paper's comparison, in report order.
pub const METHODS: [&str; 4] = ["inverse_model", "no_imitation", "nearest_neighbour", "tps_rpm"];

/// The paper's generalisation conditions: the same model on another rope or table.
const GENERALISATION: [(&str, &str); 3] = [("white_jute", "green"), ("black_cotton", "green"), ("red", "white")];

#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Where the report, the demonstrations and the runs' MCAP logs go.
    #[arg(long, default_value = "data/generated/eval")]
    pub out: PathBuf,
    /// The trained model (default: `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Repeats of each demonstration per method (the paper: 10).
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    /// Demonstrations per shape, seeds 1..=N (the paper: 2).
    #[arg(long, default_value_t = 2)]
    pub demos_per_shape: usize,
    /// Knot-tying trials per method (the paper: 50); 0 skips the knot.
    #[arg(long, default_value_t = 50)]
    pub knot_trials: usize,
    /// Shapes to imitate (comma-separated: L, S, W).
    #[arg(long, value_delimiter = ',', default_value = "L,S,W")]
    pub shapes: Vec<String>,
    /// Methods to compare (comma-separated, from inverse_model, no_imitation, nearest_neighbour, tps_rpm).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "inverse_model,no_imitation,nearest_neighbour,tps_rpm"
    )]
    pub methods: Vec<String>,
    /// Another inverse model compared as a method of its own, `NAME=DIR` (repeatable): with
    /// imitation, on the same demonstrations and starts (e.g. the active-versus-random experiment).
    #[arg(long = "extra-model", value_parser = parse_extra_model)]
    pub extra_models: Vec<(String, PathBuf)>,
    /// Robot nodes (and worker threads) run side by side (default: the machine's cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Largest start-state displacement between repeats, millimetres.
    #[arg(long, default_value_t = 5.0)]
    pub perturb_mm: f64,
    /// Repeats per demonstration on each generalisation condition (0 skips them).
    #[arg(long, default_value_t = 10)]
    pub generalisation_repeats: usize,
    /// Validation images embedded in the t-SNE figure.
    #[arg(long, default_value_t = 300)]
    pub tsne_images: usize,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ImitateArgs {
    /// A demonstration: a folder of images (with `demo.json` from `ropeline demo`, the robot
    /// starts from its true first state), an MCAP file (`ropeline demo --mcap`, or a camera's
    /// recording: its RGB frames in order), or a scripted one by id, `sim-<shape>-<seed>`.
    #[arg(long)]
    pub demo: String,
    /// inverse_model, no_imitation, nearest_neighbour or tps_rpm.
    #[arg(long, default_value = "inverse_model")]
    pub policy: String,
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Where the run's MCAP log and `run.json` go.
    #[arg(long, default_value = "data/generated/imitate")]
    pub out: PathBuf,
    /// A robot's Zenoh endpoint; without it the simulator's robot node is started on loopback.
    #[arg(long)]
    pub connect: Option<String>,
    #[arg(long, default_value = ropeline_schemas::bus::DEFAULT_ROBOT)]
    pub robot: String,
}

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Shapes (comma-separated: L, S, W, overhand_knot).
    #[arg(long, value_delimiter = ',', default_value = "L,S,W,overhand_knot")]
    pub shapes: Vec<String>,
    /// Demonstrations per shape, seeds 1..=N.
    #[arg(long, default_value_t = 2)]
    pub count: u64,
    #[arg(long, default_value = "red")]
    pub rope: String,
    #[arg(long, default_value = "green")]
    pub table: String,
    #[arg(long, default_value = "data/generated/demos")]
    pub out: PathBuf,
    /// Also record each demonstration that has actions as `<out>/<id>.mcap`, by replaying it on
    /// the simulator's robot node (source `demo`; `ropeline ingest` takes it into the store).
    #[arg(long)]
    pub mcap: bool,
}

fn parse_extra_model(arg: &str) -> Result<(String, PathBuf), String> {
    match arg.split_once('=') {
        Some((name, dir)) if !name.is_empty() && !dir.is_empty() && !METHODS.contains(&name) => {
            Ok((name.to_owned(), PathBuf::from(dir)))
        }
        _ => Err(format!(
            "{arg:?}: use NAME=DIR, with a NAME other than {}",
            METHODS.join(", ")
        )),
    }
}

fn parse_shape(name: &str) -> Result<Shape> {
    Shape::ALL
        .into_iter()
        .find(|s| s.name().eq_ignore_ascii_case(name.trim()))
        .ok_or_else(|| anyhow!("unknown shape {name:?}; use L, S, W or overhand_knot"))
}

fn sim_config(rope: &str, table: &str) -> Result<SimConfig> {
    let r: RopePreset = rope.parse().map_err(|e| anyhow!("rope {rope:?}: {e}"))?;
    let t: TablePreset = table.parse().map_err(|e| anyhow!("table {table:?}: {e}"))?;
    Ok(SimConfig::preset(r, t))
}

/// Scripted demonstrations of `shapes`, seeds `1..=count`, in the given world.
fn make_demos(shapes: &[Shape], count: u64, sim: &SimConfig) -> Result<Vec<Demonstration>> {
    let cfg = DemoConfig {
        sim: sim.clone(),
        ..DemoConfig::default()
    };
    let mut demos = Vec::new();
    for &shape in shapes {
        for seed in 1..=count {
            demos.push(demonstrate(shape, seed, &cfg).with_context(|| format!("demonstrating {shape} (seed {seed})"))?);
        }
    }
    Ok(demos)
}

pub fn run_demo(args: DemoArgs) -> Result<Outcome> {
    let shapes = args.shapes.iter().map(|s| parse_shape(s)).collect::<Result<Vec<_>>>()?;
    let sim = sim_config(&args.rope, &args.table)?;
    let demos = make_demos(&shapes, args.count, &sim)?;
    for demo in &demos {
        let dir = args.out.join(&demo.id);
        save_demo_folder(demo, &dir).with_context(|| format!("writing {}", dir.display()))?;
        println!("{}: {} images in {}", demo.id, demo.images.len(), dir.display());
    }
    if args.mcap {
        let mut spec = SimNodeSpec::new("demo", 0);
        spec.rope = args.rope.clone();
        spec.table = args.table.clone();
        let node = simnode::spawn(&spec)?;
        for demo in demos.iter().filter(|d| !d.actions.is_empty()) {
            let path = record_demo(demo, &node.endpoint, &args.out)?;
            println!("{}: recorded {}", demo.id, path.display());
        }
        for demo in demos.iter().filter(|d| d.actions.is_empty()) {
            println!("{}: arranged by hand, no actions to replay; no MCAP", demo.id);
        }
    }
    Ok(Outcome::Success)
}

/// Replays a scripted demonstration on a robot node from its true first state, recording it:
/// the reset (with that state), each action with source `demo`, and the frame after each.
fn record_demo(demo: &Demonstration, endpoint: &str, out: &Path) -> Result<PathBuf> {
    let mut robot = RobotClient::open(&[endpoint.to_owned()], "demo")?;
    robot.record_to(RecorderConfig::new(out, &demo.id), demo.seed)?;
    robot.reset(Some(&serde_json::to_value(&demo.states[0])?), "demonstration_start")?;
    for action in &demo.actions {
        robot.execute(action, ropeline_schemas::Source::Demo)?;
    }
    let files = robot.finish_recording()?;
    robot.close()?;
    let [file] = &files[..] else {
        bail!("recording {} wrote {} files, expected one", demo.id, files.len());
    };
    // One file per demonstration, named by its id.
    let path = out.join(format!("{}.mcap", demo.id));
    std::fs::rename(file, &path).with_context(|| format!("renaming {} to {}", file.display(), path.display()))?;
    Ok(path)
}

/// The learned policies and the nearest-neighbour index, loaded once for every world evaluated.
struct Learned {
    model: InverseModel,
    /// Built only when a requested method needs it (it reads the whole snapshot's thumbnails).
    nearest: Option<NearestNeighbourPolicy>,
    extra: Vec<(String, InverseModel)>,
}

impl Learned {
    fn load(config: &Config, model_dir: &Path, extra: &[(String, PathBuf)], methods: &[String]) -> Result<Self> {
        let load = |what: &str, dir: &Path| {
            InverseModel::load(dir).with_context(|| format!("loading {what} in {}", dir.display()))
        };
        let model = load("the model", model_dir)?;
        let nearest = if methods.iter().any(|m| m == "nearest_neighbour") {
            Some(NearestNeighbourPolicy {
                index: nearest_index(config, model.card().shards.snapshot)?,
                filter: Filter {
                    split: Some(Split::Train),
                    ..Filter::default()
                },
            })
        } else {
            None
        };
        let extra = extra
            .iter()
            .map(|(name, dir)| Ok((name.clone(), load(&format!("the model {name}"), dir)?)))
            .collect::<Result<_>>()?;
        Ok(Self { model, nearest, extra })
    }

    /// Method `name`; `tps` is the world's TPS-RPM baseline (its segmentation depends on the world).
    fn method<'a>(&'a self, name: &str, tps: &'a TpsRpmPolicy) -> Result<Method<'a>> {
        let (policy, goal): (&(dyn Policy + Sync), GoalMode) = match name {
            "inverse_model" => (&self.model, GoalMode::EachStep),
            "no_imitation" => (&self.model, GoalMode::FinalOnly),
            "nearest_neighbour" => match &self.nearest {
                Some(nearest) => (nearest, GoalMode::EachStep),
                None => bail!("the nearest-neighbour index was not loaded (a bug: it is loaded when asked for)"),
            },
            "tps_rpm" => (tps, GoalMode::EachStep),
            other => match self.extra.iter().find(|(n, _)| n == other) {
                Some((_, model)) => (model, GoalMode::EachStep),
                None => bail!("unknown method {other:?}; use one of {}", METHODS.join(", ")),
            },
        };
        Ok(Method {
            name: name.to_owned(),
            policy,
            goal,
        })
    }
}

/// The nearest-neighbour baseline searches the training pairs of the model's own snapshot.
fn nearest_index(config: &Config, snapshot: u64) -> Result<KnnIndex> {
    let root = config.store.root.as_str();
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    let snap = store
        .snapshot(SnapshotId(snapshot))
        .with_context(|| format!("pinning snapshot {snapshot}, the model's training data"))?;
    ropeline_index::build(&snap).context("building the nearest-neighbour baseline's index")
}

/// Robot nodes for one world, and a recording client of each.
struct Robots {
    _nodes: Vec<SimNode>,
    clients: Vec<RobotClient>,
}

fn start_robots(rope: &str, table: &str, workers: usize, runs_dir: &Path) -> Result<Robots> {
    let mut nodes = Vec::new();
    let mut clients = Vec::new();
    for i in 0..workers.max(1) {
        let robot = format!("eval-{i}");
        let mut spec = SimNodeSpec::new(&robot, i as u64);
        spec.rope = rope.to_owned();
        spec.table = table.to_owned();
        // Only the frames before and after each action matter here; periodic ones cost decoding.
        spec.frame_rate_hz = 0.0;
        let node = simnode::spawn(&spec)?;
        let mut client = RobotClient::open(std::slice::from_ref(&node.endpoint), &robot)?;
        client.record_to(RecorderConfig::new(runs_dir, &robot), 0)?;
        nodes.push(node);
        clients.push(client);
    }
    Ok(Robots { _nodes: nodes, clients })
}

fn progress_bar(total: usize, hidden: bool, what: &str) -> ProgressBar {
    if hidden {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} runs, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(what.to_owned());
    bar
}

/// One world's evaluation: demonstrations, runs, summaries.
struct WorldRun {
    demos: Vec<Demonstration>,
    outcomes: Vec<RunOutcome>,
    shapes: Vec<ShapeResult>,
    knot: Vec<ropeline_eval::results::KnotResult>,
    calibration: CameraCalibration,
}

struct WorldPlan<'a> {
    rope: &'a str,
    table: &'a str,
    shapes: &'a [Shape],
    cfg: EvalConfig,
}

fn evaluate_world(args: &EvalArgs, learned: &Learned, plan: &WorldPlan<'_>) -> Result<WorldRun> {
    let condition = format!("{}-{}", plan.rope, plan.table);
    // A rerun replaces this condition's demonstrations and logs, so none of the last run's remain
    // beside a report they no longer belong to.
    for sub in ["demos", "runs"] {
        let dir = args.out.join(sub).join(&condition);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
    }
    let sim = sim_config(plan.rope, plan.table)?;
    let demos = make_demos(plan.shapes, args.demos_per_shape as u64, &sim)?;
    for demo in &demos {
        let dir = args.out.join("demos").join(&condition).join(&demo.id);
        save_demo_folder(demo, &dir).with_context(|| format!("writing {}", dir.display()))?;
    }
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let mut robots = start_robots(plan.rope, plan.table, workers, &args.out.join("runs").join(&condition))?;
    let info = robots.clients[0].info()?;
    let segment = robots.clients[0].segment_config()?;
    let tps = TpsRpmPolicy::new(segment, info.calibration.clone());
    let methods = method_names(args)
        .iter()
        .map(|m| learned.method(m, &tps))
        .collect::<Result<Vec<_>>>()?;
    let specs = evaluate::plan_runs(&demos, methods.len(), &plan.cfg);
    let bar = progress_bar(specs.len(), args.no_progress, &condition);
    let outcomes = evaluate::run_all(&mut robots.clients, &demos, &methods, &specs, &plan.cfg, &|done, _| {
        bar.set_position(done as u64)
    });
    bar.finish_and_clear();
    for client in &mut robots.clients {
        client.finish_recording()?;
    }
    report_failures(&condition, &outcomes);
    Ok(WorldRun {
        shapes: evaluate::summarise(&demos, &methods, &outcomes),
        knot: evaluate::knot_table(&methods, &outcomes, &demos),
        demos,
        outcomes,
        calibration: info.calibration,
    })
}

/// The requested methods, then the extra models.
fn method_names(args: &EvalArgs) -> Vec<String> {
    let mut names = args.methods.clone();
    names.extend(args.extra_models.iter().map(|(n, _)| n.clone()));
    names
}

fn report_failures(condition: &str, outcomes: &[RunOutcome]) {
    let failed: Vec<&RunOutcome> = outcomes.iter().filter(|o| o.result.is_err()).collect();
    for o in failed.iter().take(5) {
        if let Err(e) = &o.result {
            eprintln!(
                "warning: {condition}: run (demo {}, method {}, repeat {}) failed: {e}",
                o.spec.demo, o.spec.method, o.spec.repeat
            );
        }
    }
    if !failed.is_empty() {
        eprintln!(
            "warning: {condition}: {} of {} runs failed; they are left out of the curves",
            failed.len(),
            outcomes.len()
        );
    }
}

pub fn run_eval(args: EvalArgs, config: &Config) -> Result<Outcome> {
    let started = Instant::now();
    let model_dir = args
        .model_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.train.model_dir));
    let mut shapes = args.shapes.iter().map(|s| parse_shape(s)).collect::<Result<Vec<_>>>()?;
    if args.knot_trials > 0 && !shapes.contains(&Shape::OverhandKnot) {
        shapes.push(Shape::OverhandKnot);
    }
    let cfg = EvalConfig {
        repeats: args.repeats,
        knot_trials: args.knot_trials,
        start_perturbation_m: args.perturb_mm / 1000.0,
        ..EvalConfig::default()
    };
    let learned = Learned::load(config, &model_dir, &args.extra_models, &args.methods)?;
    let main = evaluate_world(
        &args,
        &learned,
        &WorldPlan {
            rope: "red",
            table: "green",
            shapes: &shapes,
            cfg: cfg.clone(),
        },
    )?;
    let mut generalisation = Vec::new();
    if args.generalisation_repeats > 0 {
        let shape_only: Vec<Shape> = shapes.iter().copied().filter(|&s| s != Shape::OverhandKnot).collect();
        for (rope, table) in GENERALISATION {
            let world = evaluate_world(
                &args,
                &learned,
                &WorldPlan {
                    rope,
                    table,
                    shapes: &shape_only,
                    cfg: EvalConfig {
                        repeats: args.generalisation_repeats,
                        knot_trials: 0,
                        ..cfg.clone()
                    },
                },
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
            model: model_identity(&model_dir, model),
            snapshot: Some(model.card().shards.snapshot),
            rope: "red".into(),
            table: "green".into(),
            repeats: args.repeats,
            demos_per_shape: args.demos_per_shape,
            points: cfg.imitate.points,
            code_version: model.card().code_version.clone(),
            wall_s: started.elapsed().as_secs_f64(),
        },
        methods: method_names(&args),
        shapes: main.shapes.clone(),
        knot: main.knot.clone(),
        generalisation,
    };
    let images = ReportImages {
        strips: strips(&main, &args.methods),
        heatmaps: heatmaps(model, &main.demos, &main.calibration)?,
        features: validation_features(model, args.tsne_images)?,
    };
    saved::save(&args.out.join(REPORT_INPUT), &images)?;
    let files = render(&results, &images, &args.out)?;
    record_in_store(config, &results)?;
    print_summary(&results);
    println!(
        "report: {} ({} figures), numbers in {}",
        files.html.display(),
        files.figures.len(),
        files.json.display()
    );
    Ok(Outcome::Success)
}

/// Where `ropeline eval` keeps the report's images, for `ropeline report`.
const REPORT_INPUT: &str = "report-input";

fn render(results: &EvalResults, images: &ReportImages, out: &Path) -> Result<ropeline_eval::report::ReportFiles> {
    let input = ReportInput {
        results,
        strips: &images.strips,
        heatmaps: &images.heatmaps,
        features: &images.features,
        tsne_seed: 0,
    };
    write_report(&input, out).with_context(|| format!("writing the report into {}", out.display()))
}

#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// A finished evaluation's folder (what `ropeline eval --out` wrote).
    #[arg(default_value = "data/generated/eval")]
    pub eval_dir: PathBuf,
    /// Write the report here instead of into the evaluation's folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Redraws the report of a finished evaluation from its `report.json` and saved images.
pub fn run_report(args: ReportArgs) -> Result<Outcome> {
    let path = args.eval_dir.join("report.json");
    let bytes = std::fs::read(&path)
        .with_context(|| format!("reading {}; run `ropeline eval` (or `make eval`) first", path.display()))?;
    let report: serde_json::Value =
        serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))?;
    let results: EvalResults = serde_json::from_value(report["results"].clone())
        .with_context(|| format!("{} holds no evaluation results", path.display()))?;
    let images = saved::load(&args.eval_dir.join(REPORT_INPUT))?;
    let out = args.out.unwrap_or(args.eval_dir);
    let files = render(&results, &images, &out)?;
    println!("report: {} ({} figures)", files.html.display(), files.figures.len());
    Ok(Outcome::Success)
}

/// The model's name and what identifies it: its directory and training lineage.
fn model_identity(dir: &Path, model: &InverseModel) -> String {
    let card = model.card();
    format!(
        "{} (shards {}, step {})",
        dir.display(),
        card.shards.set_id,
        card.global_step
    )
}

/// Fig. 5: per shape, the first demonstration's first repeat by the first method.
fn strips(world: &WorldRun, methods: &[String]) -> Vec<ExecutionStrip> {
    let mut out: Vec<ExecutionStrip> = Vec::new();
    for o in &world.outcomes {
        let demo = &world.demos[o.spec.demo];
        if o.spec.method != 0 || o.spec.repeat != 0 || out.iter().any(|s| s.shape == demo.shape.name()) {
            continue;
        }
        if let Ok(run) = &o.result {
            out.push(evaluate::execution_strip(demo, &methods[0], run, &world.calibration));
        }
    }
    out
}

/// Fig. 1: the model's pick distribution for each shape demonstration's first step.
fn heatmaps(
    model: &InverseModel,
    demos: &[Demonstration],
    calibration: &CameraCalibration,
) -> Result<Vec<PickHeatmap>> {
    let mut out = Vec::new();
    for demo in demos.iter().filter(|d| d.seed == 1 && d.images.len() >= 2) {
        let (current, goal) = (&demo.images[0], &demo.images[1]);
        let p = model.predict(
            &Observation::new(demo.image_size, current)?,
            &Observation::new(demo.image_size, goal)?,
        )?;
        out.push(PickHeatmap {
            title: format!("{}: first step", demo.id),
            image_size: demo.image_size,
            image: current.clone(),
            goal: goal.clone(),
            pick_probs: p.pick_probs,
            chosen: evaluate::drawn(&p.action, calibration),
        });
    }
    Ok(out)
}

/// Fig. 2: the model's image features of up to `limit` validation "before" images.
fn validation_features(model: &InverseModel, limit: usize) -> Result<Vec<FeatureSample>> {
    let dir = PathBuf::from(&model.card().shards.dir);
    let set = match ShardSet::open(&dir) {
        Ok(set) => set,
        Err(e) => {
            eprintln!(
                "warning: no t-SNE figure: the model's shard set {} cannot be read ({e})",
                dir.display()
            );
            return Ok(Vec::new());
        }
    };
    let side = set.input_size();
    let size = ropeline_schemas::ImageSize::new(side, side);
    let mut samples = Vec::new();
    for sample in set.reader(Split::Val, &ReadOptions::default())?.take(limit) {
        samples.push(sample?);
    }
    let observations = samples
        .iter()
        .map(|s| Observation::new(size, &s.before))
        .collect::<Result<Vec<_>, _>>()?;
    let features = model.features(&observations)?;
    Ok(samples
        .iter()
        .zip(features)
        .map(|(s, features)| FeatureSample {
            label: s.transition_id.clone(),
            features,
            thumbnail: ropeline_shard::resize_rgb(&s.before, size, 32),
        })
        .collect())
}

/// Each evaluation is kept beside the data it measured: `<store>/_evaluations/<time>.json`.
fn record_in_store(config: &Config, results: &EvalResults) -> Result<()> {
    let root = Path::new(&config.store.root);
    if !root.is_dir() {
        return Ok(());
    }
    let dir = root.join("_evaluations");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let stamp = time::OffsetDateTime::now_utc().unix_timestamp_nanos();
    let path = dir.join(format!("eval-{stamp}-{}.json", std::process::id()));
    std::fs::write(&path, serde_json::to_vec_pretty(results)?).with_context(|| format!("writing {}", path.display()))
}

fn print_summary(results: &EvalResults) {
    println!("final-step TPS-RPM distance to the demonstration, px (mean ± std over runs):");
    for shape in &results.shapes {
        let cells: Vec<String> = shape
            .curves
            .iter()
            .map(|c| match c.steps.last() {
                Some(s) => format!("{} {:.1} ± {:.1}", c.method, s.mean_px, s.std_px),
                None => format!("{} -", c.method),
            })
            .collect();
        println!("  {:<14} {}", shape.shape, cells.join("   "));
    }
    for k in &results.knot {
        println!("  knot: {} {}/{}", k.method, k.successes, k.trials);
    }
}

pub fn run_imitate(args: ImitateArgs, config: &Config) -> Result<Outcome> {
    let model_dir = args
        .model_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.train.model_dir));
    let (images, start, id) = load_demo(&args.demo)?;
    let (_node, endpoint) = match &args.connect {
        Some(e) => (None, e.clone()),
        None => {
            let node = simnode::spawn(&SimNodeSpec::new(&args.robot, 0))?;
            let e = node.endpoint.clone();
            (Some(node), e)
        }
    };
    let run_dir = args.out.join(format!("{id}-{}", args.policy));
    let mut robot = RobotClient::open(&[endpoint], &args.robot)?;
    robot.record_to(RecorderConfig::new(&run_dir, "imitate"), 0)?;
    let info = robot.info()?;
    let segment = robot.segment_config()?;
    let learned = Learned::load(config, &model_dir, &[], std::slice::from_ref(&args.policy))?;
    let tps = TpsRpmPolicy::new(segment, info.calibration.clone());
    let method = learned.method(&args.policy, &tps)?;
    let cfg = ropeline_eval::ImitateConfig {
        goal: method.goal,
        ..Default::default()
    };
    let run = ropeline_eval::imitate(&mut robot, &images, start.as_ref(), method.policy, &cfg)?;
    let files = robot.finish_recording()?;
    let record = serde_json::json!({
        "demo": id,
        "policy": args.policy,
        "model": model_identity(&model_dir, &learned.model),
        "actions": run.actions,
        "snapped": run.snapped,
        "distances_px": run.distances_px,
        "mcap": files,
    });
    let path = run_dir.join("run.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&record)?)
        .with_context(|| format!("writing {}", path.display()))?;
    for (t, d) in run.distances_px.iter().enumerate() {
        println!(
            "step {}: distance {d:.2} px{}",
            t + 1,
            if run.snapped[t] {
                " (pick snapped onto the rope)"
            } else {
                ""
            }
        );
    }
    println!("run recorded in {}", run_dir.display());
    Ok(Outcome::Success)
}

type DemoImages = Vec<(ropeline_schemas::ImageSize, Vec<u8>)>;

/// A demonstration recorded as MCAP. With reset and action results in it (`ropeline demo --mcap`,
/// or any ropeline recording), the images are the frames after the first reset and after each
/// action; a camera's bare recording gives every `rgb8` frame in log order. The first reset
/// request carrying a true rope state (a simulator recording) gives the start.
fn load_mcap_demo(path: &Path) -> Result<(DemoImages, Option<serde_json::Value>)> {
    use ropeline_schemas::bus::{
        ActionResult, CameraImage, JsonMessage, McapTopic, PixelEncoding, ResetRequest, ResetResult,
    };
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let log = ropeline_collect::read_log(&bytes)
        .with_context(|| format!("reading the MCAP demonstration {}", path.display()))?;
    let bad = |n: usize, what: &str| format!("{}: message {n} is not {what}", path.display());
    let mut frames: Vec<(u32, (ropeline_schemas::ImageSize, Vec<u8>))> = Vec::new();
    let mut shown: Vec<u64> = Vec::new();
    let mut start = None;
    for (n, m) in log.messages.iter().enumerate() {
        match m.topic {
            Some(McapTopic::Rgb) => {
                let image = CameraImage::from_cdr(&m.data).with_context(|| bad(n, "a camera image"))?;
                if image.encoding == PixelEncoding::Rgb8 {
                    frames.push((m.sequence, (image.size, image.data)));
                }
            }
            Some(McapTopic::ResetRequest) if start.is_none() => {
                start = ResetRequest::from_json(&m.data)
                    .with_context(|| bad(n, "a reset request"))?
                    .rope_state;
            }
            Some(McapTopic::ResetResult) if shown.is_empty() => {
                shown.push(
                    ResetResult::from_json(&m.data)
                        .with_context(|| bad(n, "a reset result"))?
                        .frame_after,
                );
            }
            Some(McapTopic::ActionResult) => {
                shown.push(
                    ActionResult::from_json(&m.data)
                        .with_context(|| bad(n, "an action result"))?
                        .frame_after,
                );
            }
            _ => {}
        }
    }
    if let Some(why) = &log.truncated {
        eprintln!("warning: {} ends early ({why}); using what is complete", path.display());
    }
    if shown.is_empty() {
        return Ok((frames.into_iter().map(|(_, f)| f).collect(), start));
    }
    let images = shown
        .iter()
        .map(|&id| {
            frames
                .iter()
                .find(|(seq, _)| u64::from(*seq) == id)
                .map(|(_, f)| f.clone())
                .ok_or_else(|| {
                    anyhow!(
                        "{}: frame {id}, shown after a reset or action, is not in the log",
                        path.display()
                    )
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((images, start))
}

/// A demonstration's images, its true start state when known, and its id.
fn load_demo(demo: &str) -> Result<(DemoImages, Option<serde_json::Value>, String)> {
    let path = Path::new(demo);
    if path.is_file() && path.extension().is_some_and(|e| e == "mcap") {
        let (images, start) = load_mcap_demo(path)?;
        let id = path
            .file_stem()
            .map_or_else(|| demo.to_owned(), |n| n.to_string_lossy().into_owned());
        return Ok((images, start, id));
    }
    if path.is_dir() {
        let images =
            ropeline_eval::load_image_folder(path).with_context(|| format!("reading the demonstration {demo}"))?;
        let record = path.join("demo.json");
        let start = if record.is_file() {
            let bytes = std::fs::read(&record).with_context(|| format!("reading {}", record.display()))?;
            let r: ropeline_eval::demo::DemoRecord = serde_json::from_slice(&bytes)
                .with_context(|| format!("{} is not a demonstration record", record.display()))?;
            r.states.first().map(serde_json::to_value).transpose()?
        } else {
            None
        };
        let id = path
            .file_name()
            .map_or_else(|| demo.to_owned(), |n| n.to_string_lossy().into_owned());
        return Ok((images, start, id));
    }
    let parts: Vec<&str> = demo.splitn(3, '-').collect();
    let [prefix, shape, seed] = parts[..] else {
        bail!("--demo {demo:?} is neither a folder nor a scripted id like sim-L-1");
    };
    if prefix != "sim" {
        bail!("--demo {demo:?} is neither a folder nor a scripted id like sim-L-1");
    }
    let seed: u64 = seed.parse().with_context(|| format!("the seed of --demo {demo:?}"))?;
    let d = demonstrate(parse_shape(shape)?, seed, &DemoConfig::default())?;
    let start = serde_json::to_value(&d.states[0])?;
    let images = d.images.iter().map(|rgb| (d.image_size, rgb.clone())).collect();
    Ok((images, Some(start), d.id))
}
