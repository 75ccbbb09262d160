//! `ropeline active-round`: one round of active data collection end to end (Nair et al. 2017,
//! Section IV-E): pin the store's latest snapshot and the current model, collect toward goals of
//! the goal buffer with the model's actions, ingest the round's logs, build the next shards, train
//! the next model, and write the round's summary.
//!
//! Round `k` lives in `<rounds dir>/<k>/` (default `<store>/_rounds/<k>/`):
//! `state.json` (the pinned plan and each finished step, replaced atomically), `raw/` (the MCAP
//! logs; written into `raw.partial/` and renamed when the collection is complete), `model/` (the
//! next model, its card and checkpoints) and `summary.json` (written last: the round is finished).
//! Goal buffers live in `<store>/_goal_buffers/<id>/`.
//!
//! Rerunning a finished round does nothing. A round that stopped part way resumes at its first
//! unfinished step: an unfinished collection is thrown away and redone with the same seeds (so the
//! same logs), ingest skips logs already in the store, shard sets are found again by their id, and
//! training continues from its checkpoint.
//!
//! Test hook: `ROPELINE_FAILPOINT=active.kill_after_actions:<n>` SIGKILLs the process when the
//! policy is asked for action `n + 1`, in the middle of the collection.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result, bail};
use ropeline_active::{GOAL_BUFFERS_DIR, GoalBuffer, GoalDirectedPolicy, GoalProgress, GoalSource, PolicyStats};
use ropeline_collect::{CollectConfig, Decision, Observation, Policy, RecorderConfig, collect};
use ropeline_schemas::bus::DEFAULT_ROBOT;
use ropeline_schemas::policy::Observation as ModelObservation;
use ropeline_schemas::{ImageSize, Split};
use ropeline_shard::{ReadOptions, ShardConfig, ShardSet};
use ropeline_sim::{RopePreset, SimConfig, TablePreset};
use ropeline_store::Store;
use ropeline_train::model::ModelConfig;
use ropeline_train::{Accuracy, AccuracyCounter, InverseModel};
use serde::{Deserialize, Serialize};

use crate::Outcome;
use crate::cmd::train::TrainKnobs;
use crate::config::Config;
use crate::simnode::{self, SimNodeSpec};

/// The failpoint that kills the process part way through the collection.
pub const KILL_FAILPOINT: &str = "active.kill_after_actions";
const STATE_FILE: &str = "state.json";
const SUMMARY_FILE: &str = "summary.json";
const STATE_VERSION: u32 = 1;

/// How the next model is trained from the parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum TrainMode {
    /// Start from the parent's weights (all of them, streams not frozen).
    FineTune,
    /// Train from scratch on all the data up to this round.
    Retrain,
}

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Round to run or resume (default: the one after the highest finished round).
    #[arg(long)]
    pub round: Option<u32>,
    /// Where rounds live (default `<store root>/_rounds`).
    #[arg(long)]
    pub rounds_dir: Option<PathBuf>,
    /// Round 0's model, the parent of round 1 (default `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Actions to collect this round.
    #[arg(long, default_value_t = 500)]
    pub actions: u64,
    /// Seed of the round's collection and simulator, mixed with the round number.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Reset the rope after this many actions.
    #[arg(long, default_value_t = 50)]
    pub reset_every: u64,
    /// Actions toward one sampled goal before sampling the next (the paper: 1).
    #[arg(long, default_value_t = 1)]
    pub actions_per_goal: u32,
    /// A folder of PNG/JPEG goal images (default: a buffer arranged in the simulator).
    #[arg(long)]
    pub goals: Option<PathBuf>,
    /// Goals to arrange in the simulator.
    #[arg(long, default_value_t = 50)]
    pub goal_count: usize,
    /// Seed of the simulator's goal arrangements.
    #[arg(long, default_value_t = 0)]
    pub goal_seed: u64,
    /// Zenoh endpoint of a real robot (repeatable); without it the simulator's node is started.
    #[arg(long)]
    pub connect: Vec<String>,
    #[arg(long, default_value = DEFAULT_ROBOT)]
    pub robot: String,
    /// Rope preset of the simulator: red, white_jute, black_cotton.
    #[arg(long, default_value = "red")]
    pub rope: String,
    /// Table preset of the simulator: green, white.
    #[arg(long, default_value = "green")]
    pub table: String,
    /// Image width of the simulator's camera.
    #[arg(long, default_value_t = 240)]
    pub width: u32,
    /// Image height of the simulator's camera.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    #[arg(long, value_enum, default_value = "fine-tune")]
    pub train_mode: TrainMode,
    #[command(flatten)]
    pub knobs: TrainKnobs,
    /// Skip the nearest-neighbour baseline in the new model's card.
    #[arg(long)]
    pub no_baseline: bool,
    /// Hide progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

/// What the robot is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Target {
    /// The simulator's robot node, started on loopback for the round.
    Simulator {
        rope: String,
        table: String,
        width: u32,
        height: u32,
    },
    /// A robot already on the bus.
    Robot { connect: Vec<String> },
}

/// Where the goals come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum GoalsFrom {
    Simulator { count: usize, seed: u64 },
    Folder { path: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct TrainOptions {
    mode: TrainMode,
    #[serde(flatten)]
    knobs: TrainKnobs,
    no_baseline: bool,
}

/// The options that decide what a round computes; a resumed round must be given the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RoundOptions {
    seed: u64,
    actions: u64,
    reset_every: u64,
    actions_per_goal: u32,
    robot: String,
    target: Target,
    goals: GoalsFrom,
    train: TrainOptions,
}

impl RoundOptions {
    fn of(args: &Args) -> Result<Self> {
        let target = if args.connect.is_empty() {
            Target::Simulator {
                rope: args.rope.clone(),
                table: args.table.clone(),
                width: args.width,
                height: args.height,
            }
        } else {
            Target::Robot {
                connect: args.connect.clone(),
            }
        };
        let goals = match &args.goals {
            Some(p) => GoalsFrom::Folder {
                path: std::path::absolute(p)
                    .unwrap_or_else(|_| p.clone())
                    .display()
                    .to_string(),
            },
            None if !args.connect.is_empty() => {
                bail!("with --connect (a real robot), give --goals <folder of photos of the arranged rope>")
            }
            None => GoalsFrom::Simulator {
                count: args.goal_count.max(1),
                seed: args.goal_seed,
            },
        };
        Ok(Self {
            seed: args.seed,
            actions: args.actions,
            reset_every: args.reset_every.max(1),
            actions_per_goal: args.actions_per_goal.max(1),
            robot: args.robot.clone(),
            target,
            goals,
            train: TrainOptions {
                mode: args.train_mode,
                knobs: args.knobs.clone(),
                no_baseline: args.no_baseline,
            },
        })
    }

    /// The seed of round `k`'s collector and simulator.
    fn round_seed(&self, k: u32) -> u64 {
        self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(u64::from(k))
    }
}

/// What a round is pinned to when it starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Plan {
    round: u32,
    options: RoundOptions,
    parent_model_dir: String,
    parent_model_id: String,
    snapshot_in: u64,
    goal_buffer_id: String,
    goal_buffer_dir: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Collected {
    actions: u64,
    resets: u64,
    failed_actions: u64,
    dropped_actions: u64,
    robot_time_ns: u64,
    /// Log files, relative to the round directory.
    files: Vec<String>,
    policy: PolicyStats,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Ingested {
    snapshot_out: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Sharded {
    set_id: String,
    dir: String,
    snapshot: u64,
    train_samples: u64,
    val_samples: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Trained {
    model_dir: String,
    model_id: String,
}

/// `state.json`: the plan and what is done. Each step's output is `Some` once it finished.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RoundState {
    version: u32,
    plan: Plan,
    collected: Option<Collected>,
    ingested: Option<Ingested>,
    sharded: Option<Sharded>,
    trained: Option<Trained>,
}

/// Validation accuracy of the parent and the new model on the same pairs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Comparison {
    pairs: u64,
    parent: Option<Accuracy>,
    model: Option<Accuracy>,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Summary {
    round: u32,
    parent_model: ModelRef,
    model: ModelRef,
    snapshot_in: u64,
    snapshot_out: u64,
    shard_set: Sharded,
    goal_buffer: String,
    train_mode: TrainMode,
    actions: u64,
    resets: u64,
    failed_actions: u64,
    dropped_actions: u64,
    predicted_actions: u64,
    random_fallbacks: u64,
    /// Per goal: thumbnail distance (32×32, mean absolute difference, 0–255) before and after.
    goals: Vec<GoalProgress>,
    validation: Comparison,
    log_files: Vec<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ModelRef {
    id: String,
    dir: String,
}

/// Where rounds, goal buffers and round 0's model live.
struct Layout {
    rounds: PathBuf,
    goals: PathBuf,
    base_model: PathBuf,
}

impl Layout {
    fn new(args: &Args, config: &Config) -> Result<Self> {
        let root = &config.store.root;
        let local = root.strip_prefix("file://").unwrap_or(root);
        let store_dir = (!local.contains("://")).then(|| PathBuf::from(local));
        let rounds = match (&args.rounds_dir, &store_dir) {
            (Some(d), _) => d.clone(),
            (None, Some(s)) => s.join("_rounds"),
            (None, None) => bail!("the store {root} is not a local directory; pass --rounds-dir for the rounds"),
        };
        let goals = match &store_dir {
            Some(s) => s.join(GOAL_BUFFERS_DIR),
            None => rounds.join(GOAL_BUFFERS_DIR),
        };
        let base_model = args
            .model_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from(&config.train.model_dir));
        // Absolute, so the paths the round state pins hold from any working directory.
        let abs = |p: PathBuf| std::path::absolute(&p).unwrap_or(p);
        Ok(Self {
            rounds: abs(rounds),
            goals: abs(goals),
            base_model: abs(base_model),
        })
    }

    fn round_dir(&self, k: u32) -> PathBuf {
        self.rounds.join(k.to_string())
    }

    fn finished(&self, k: u32) -> bool {
        self.round_dir(k).join(SUMMARY_FILE).is_file()
    }

    /// The round after the highest finished one (1 when none is).
    fn next_round(&self) -> u32 {
        let Ok(entries) = std::fs::read_dir(&self.rounds) else {
            return 1;
        };
        entries
            .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
            .filter(|&k| self.finished(k))
            .max()
            .map_or(1, |k| k + 1)
    }

    /// Round `k`'s parent model: round 0's for round 1, else the previous round's.
    fn parent_model(&self, k: u32) -> PathBuf {
        match k {
            1 => self.base_model.clone(),
            _ => self.round_dir(k - 1).join("model"),
        }
    }
}

pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    let layout = Layout::new(&args, config)?;
    let k = args.round.unwrap_or_else(|| layout.next_round());
    if k == 0 {
        bail!("round 0 is the random collection and its model; active rounds are numbered from 1");
    }
    let dir = layout.round_dir(k);
    if layout.finished(k) {
        println!(
            "round {k} is already finished ({}); nothing to do",
            dir.join(SUMMARY_FILE).display()
        );
        return Ok(Outcome::Success);
    }
    let options = RoundOptions::of(&args)?;
    let mut state = start_or_resume(&layout, config, k, options)?;
    let progress = !args.no_progress;
    let collected = step(
        &mut state,
        &dir,
        |s| &mut s.collected,
        |s| collect_step(s, &dir, progress),
    )?;
    let ingested = step(
        &mut state,
        &dir,
        |s| &mut s.ingested,
        |_| ingest_step(&dir, config, progress),
    )?;
    let sharded = step(
        &mut state,
        &dir,
        |s| &mut s.sharded,
        |s| shard_step(s, config, &ingested),
    )?;
    let trained = step(
        &mut state,
        &dir,
        |s| &mut s.trained,
        |s| train_step(s, &dir, config, &ingested),
    )?;
    let summary = summarise(&state, collected, ingested, sharded, trained)?;
    write_atomic(&dir.join(SUMMARY_FILE), &serde_json::to_vec_pretty(&summary)?)?;
    print_summary(&summary, &dir);
    Ok(Outcome::Success)
}

/// Loads round `k`'s state, or pins a new plan: the parent model, the latest snapshot, the goals.
fn start_or_resume(layout: &Layout, config: &Config, k: u32, options: RoundOptions) -> Result<RoundState> {
    let dir = layout.round_dir(k);
    if let Some(state) = RoundState::load(&dir)? {
        if state.plan.options != options {
            bail!(
                "round {k} was started with other options ({}; see {}); rerun it with the same options, or \
                 start another round with --round",
                option_changes(&state.plan.options, &options),
                dir.join(STATE_FILE).display()
            );
        }
        println!("resuming round {k} ({})", state.next_step());
        return Ok(state);
    }
    if k > 1 && !layout.finished(k - 1) {
        bail!(
            "round {} is not finished; run `ropeline active-round --round {}` first",
            k - 1,
            k - 1
        );
    }
    let parent = layout.parent_model(k);
    InverseModel::load(&parent).with_context(|| format!("loading round {k}'s parent model in {}", parent.display()))?;
    let root = &config.store.root;
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    let snapshot_in = store.latest_snapshot()?.id().0;
    let goals = resolve_goals(&options, &layout.goals)?;
    let plan = Plan {
        round: k,
        parent_model_id: model_id(&parent)?,
        parent_model_dir: parent.display().to_string(),
        snapshot_in,
        goal_buffer_id: goals.id().to_owned(),
        goal_buffer_dir: layout.goals.join(goals.id()).display().to_string(),
        options,
    };
    let state = RoundState {
        version: STATE_VERSION,
        plan,
        collected: None,
        ingested: None,
        sharded: None,
        trained: None,
    };
    state.save(&dir)?;
    println!(
        "round {k}: parent model {} ({}), store snapshot {snapshot_in}, goal buffer {} ({} images)",
        state.plan.parent_model_id,
        parent.display(),
        goals.id(),
        goals.len()
    );
    Ok(state)
}

/// The options that differ, as `name: then → now`.
fn option_changes(then: &RoundOptions, now: &RoundOptions) -> String {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(then), serde_json::to_value(now))
    else {
        return "see the state file".into();
    };
    let changed: Vec<String> = a
        .iter()
        .filter(|(key, v)| b.get(*key) != Some(*v))
        .map(|(key, v)| {
            format!(
                "{key}: {v} then, {} now",
                b.get(key).unwrap_or(&serde_json::Value::Null)
            )
        })
        .collect();
    changed.join("; ")
}

/// Runs a step unless the state records it as done; records its output when it finishes.
fn step<T: Clone>(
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

/// The goal buffer the options ask for, saved under `goals_dir`: a user's folder, or the
/// simulator's buffer for this count, seed and world (generated the first time only).
fn resolve_goals(options: &RoundOptions, goals_dir: &Path) -> Result<GoalBuffer> {
    let buffer = match (&options.goals, &options.target) {
        (GoalsFrom::Folder { path }, _) => {
            GoalBuffer::from_folder(Path::new(path)).with_context(|| format!("reading the goal images in {path}"))?
        }
        (GoalsFrom::Simulator { count, seed }, Target::Simulator { .. }) => {
            let config = sim_config(&options.target)?;
            let source = GoalSource::Simulator {
                count: *count,
                seed: *seed,
                config: Box::new(config.clone()),
            };
            match GoalBuffer::find(goals_dir, &source)? {
                Some(b) => b,
                None => {
                    println!("arranging {count} goals in the simulator (seed {seed})");
                    GoalBuffer::generate(*count, *seed, &config).context("generating the goal buffer")?
                }
            }
        }
        (GoalsFrom::Simulator { .. }, Target::Robot { .. }) => bail!("a real robot needs --goals <folder>"),
    };
    std::fs::create_dir_all(goals_dir).with_context(|| format!("creating {}", goals_dir.display()))?;
    buffer
        .save(goals_dir)
        .with_context(|| format!("saving the goal buffer under {}", goals_dir.display()))?;
    Ok(buffer)
}

/// The simulator's world as `ropeline sim serve` builds it from the same presets and size.
fn sim_config(target: &Target) -> Result<SimConfig> {
    let Target::Simulator {
        rope,
        table,
        width,
        height,
    } = target
    else {
        bail!("no simulator: the round drives a real robot");
    };
    let rope: RopePreset = rope.parse().map_err(|e| anyhow::anyhow!("--rope: {e}"))?;
    let table: TablePreset = table.parse().map_err(|e| anyhow::anyhow!("--table: {e}"))?;
    let mut config = SimConfig::preset(rope, table);
    config.camera.width_px = *width;
    config.camera.height_px = *height;
    Ok(config)
}

/// Collects the round's actions into `raw.partial/`, renamed to `raw/` once complete. Whatever an
/// earlier, unfinished attempt left is removed first.
fn collect_step(state: &RoundState, dir: &Path, progress: bool) -> Result<Collected> {
    let plan = &state.plan;
    let (raw, partial) = (dir.join("raw"), dir.join("raw.partial"));
    for d in [&raw, &partial] {
        if d.exists() {
            println!("discarding the unfinished collection in {}", d.display());
            std::fs::remove_dir_all(d).with_context(|| format!("removing {}", d.display()))?;
        }
    }
    let model = InverseModel::load(Path::new(&plan.parent_model_dir))
        .with_context(|| format!("loading the parent model in {}", plan.parent_model_dir))?;
    let goals = GoalBuffer::load(Path::new(&plan.goal_buffer_dir))
        .with_context(|| format!("loading the goal buffer in {}", plan.goal_buffer_dir))?;
    let o = &plan.options;
    let seed = o.round_seed(plan.round);
    let (_node, connect) = robot(o, seed)?;
    let mut recorder = RecorderConfig::new(&partial, format!("round{}-{}-s{seed}", plan.round, o.robot));
    recorder.rotate_bytes = Some(1 << 30);
    let mut cc = CollectConfig::new(connect, &o.robot, recorder);
    cc.actions = o.actions;
    cc.seed = seed;
    cc.reset_every = o.reset_every;
    cc.round = plan.round;
    cc.progress = progress;
    let mut policy = Failpoint::new(GoalDirectedPolicy::new(model, goals, seed, o.actions_per_goal));
    let stop = stop_flag()?;
    let summary = collect(cc, &mut policy, &stop).context("collecting the round's actions")?;
    if summary.stopped {
        bail!(
            "the collection of round {} stopped after {} actions; rerun the same command to redo it",
            plan.round,
            summary.actions
        );
    }
    std::fs::rename(&partial, &raw).with_context(|| format!("renaming {} to {}", partial.display(), raw.display()))?;
    let files = summary
        .files
        .iter()
        .filter_map(|f| Some(format!("raw/{}", f.file_name()?.to_str()?)))
        .collect();
    Ok(Collected {
        actions: summary.actions,
        resets: summary.resets,
        failed_actions: summary.failed_actions,
        dropped_actions: summary.dropped_actions,
        robot_time_ns: summary.robot_time_ns,
        files,
        policy: policy.inner.stats(),
    })
}

/// The simulator's node started for the round (kept alive by the first value), or the robot's
/// endpoints.
fn robot(o: &RoundOptions, seed: u64) -> Result<(Option<simnode::SimNode>, Vec<String>)> {
    match &o.target {
        Target::Robot { connect } => Ok((None, connect.clone())),
        Target::Simulator {
            rope,
            table,
            width,
            height,
        } => {
            let spec = SimNodeSpec {
                rope: rope.clone(),
                table: table.clone(),
                width: *width,
                height: *height,
                ..SimNodeSpec::new(&o.robot, seed)
            };
            let node = simnode::spawn(&spec)?;
            let endpoint = node.endpoint.clone();
            Ok((Some(node), vec![endpoint]))
        }
    }
}

fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    Ok(stop)
}

/// Ingests `raw/` (logs already in the store are skipped) and returns the snapshot after it.
fn ingest_step(dir: &Path, config: &Config, progress: bool) -> Result<Ingested> {
    let args = crate::cmd::ingest::Args {
        inputs: vec![dir.join("raw").display().to_string()],
        force: false,
        report: Some(dir.join("ingest-report.json")),
        no_progress: !progress,
    };
    if crate::cmd::ingest::run(args, config)? != Outcome::Success {
        bail!(
            "ingest found damage in this round's logs (see {}); remove the round's raw/ and state.json to collect again",
            dir.join("ingest-report.json").display()
        );
    }
    let root = &config.store.root;
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    Ok(Ingested {
        snapshot_out: store.latest_snapshot()?.id().0,
    })
}

/// The stream preset of the next model: the parent's to fine-tune, else `--model` or `[train]`.
fn model_preset(state: &RoundState, config: &Config) -> Result<String> {
    let t = &state.plan.options.train;
    Ok(match t.mode {
        TrainMode::FineTune => {
            let parent = InverseModel::load(Path::new(&state.plan.parent_model_dir))?;
            parent.card().model.name.clone()
        }
        TrainMode::Retrain => t.knobs.model.clone().unwrap_or_else(|| config.train.model.clone()),
    })
}

/// The shard set of the round's output snapshot, at the next model's input size.
fn shard_step(state: &RoundState, config: &Config, ingested: &Ingested) -> Result<Sharded> {
    let preset = model_preset(state, config)?;
    let model = ModelConfig::preset(&preset).with_context(|| format!("unknown model preset `{preset}`"))?;
    let cfg = ShardConfig {
        input_size: model.input_size,
        ..crate::cmd::shard::shard_config(config)
    };
    let root = &config.store.root;
    let store = Store::open(root).with_context(|| format!("opening the store at {root}"))?;
    let shards_root = crate::cmd::shard::shards_root(root, None)?;
    let set = crate::cmd::shard::ensure_shards_at(&store, Some(ingested.snapshot_out), &cfg, &shards_root)?.set;
    println!(
        "shard set {} of snapshot {}: {} train / {} val pairs",
        set.id(),
        ingested.snapshot_out,
        set.samples(Split::Train),
        set.samples(Split::Val)
    );
    Ok(Sharded {
        set_id: set.id().to_string(),
        dir: set.dir().display().to_string(),
        snapshot: ingested.snapshot_out,
        train_samples: set.samples(Split::Train),
        val_samples: set.samples(Split::Val),
    })
}

/// Trains the next model into `<round>/model` (resuming its checkpoint) and names its parent in
/// the card.
fn train_step(state: &RoundState, dir: &Path, config: &Config, ingested: &Ingested) -> Result<Trained> {
    let plan = &state.plan;
    let t = &plan.options.train;
    let model_dir = dir.join("model");
    let init_weights = match t.mode {
        TrainMode::FineTune => Some(Path::new(&plan.parent_model_dir).join(ropeline_train::card::WEIGHTS_FILE)),
        TrainMode::Retrain => None,
    };
    let args = crate::cmd::train::TrainArgs {
        model_dir: Some(model_dir.clone()),
        knobs: TrainKnobs {
            model: Some(model_preset(state, config)?),
            ..t.knobs.clone()
        },
        patience: None,
        seed: None,
        max_minutes: None,
        init_weights,
        shard_dir: None,
        no_baseline: t.no_baseline,
        snapshot: Some(ingested.snapshot_out),
    };
    // Fine-tuning starts from a model trained on this task: nothing to keep frozen.
    let mut config = config.clone();
    config.train.freeze_stream_steps = 0;
    crate::cmd::train::run_train(args, &config)?;
    let mdir = ropeline_train::checkpoint::ModelDir::open(&model_dir)?;
    let mut card = mdir.load_card()?;
    if card.stop.is_none() {
        bail!(
            "training of {} did not finish; rerun the same command to continue",
            model_dir.display()
        );
    }
    if card.parent_model.as_deref() != Some(plan.parent_model_id.as_str()) {
        card.parent_model = Some(plan.parent_model_id.clone());
        mdir.save_card(&card)?;
    }
    Ok(Trained {
        model_id: model_id(&model_dir)?,
        model_dir: model_dir.display().to_string(),
    })
}

fn summarise(
    state: &RoundState,
    collected: Collected,
    ingested: Ingested,
    sharded: Sharded,
    trained: Trained,
) -> Result<Summary> {
    let plan = &state.plan;
    let set =
        ShardSet::open(Path::new(&sharded.dir)).with_context(|| format!("opening the shard set {}", sharded.dir))?;
    let parent = InverseModel::load(Path::new(&plan.parent_model_dir))?;
    let model = InverseModel::load(Path::new(&trained.model_dir))?;
    let (pairs, parent_acc) = val_accuracy(&parent, &set)?;
    let (_, model_acc) = val_accuracy(&model, &set)?;
    Ok(Summary {
        round: plan.round,
        parent_model: ModelRef {
            id: plan.parent_model_id.clone(),
            dir: plan.parent_model_dir.clone(),
        },
        model: ModelRef {
            id: trained.model_id,
            dir: trained.model_dir,
        },
        snapshot_in: plan.snapshot_in,
        snapshot_out: ingested.snapshot_out,
        shard_set: sharded,
        goal_buffer: plan.goal_buffer_id.clone(),
        train_mode: plan.options.train.mode,
        actions: collected.actions,
        resets: collected.resets,
        failed_actions: collected.failed_actions,
        dropped_actions: collected.dropped_actions,
        predicted_actions: collected.policy.predicted,
        random_fallbacks: collected.policy.fallbacks,
        goals: collected.policy.goals,
        validation: Comparison {
            pairs,
            parent: parent_acc,
            model: model_acc,
        },
        log_files: collected.files,
    })
}

/// A model's accuracy on the validation pairs of `set` (`None` without any).
fn val_accuracy(model: &InverseModel, set: &ShardSet) -> Result<(u64, Option<Accuracy>)> {
    let side = set.manifest().input_size;
    let size = ImageSize::new(side, side);
    let mut counter = AccuracyCounter::default();
    let mut pairs = 0u64;
    let mut batch = Vec::new();
    let mut reader = set.reader(Split::Val, &ReadOptions::default())?.peekable();
    while reader.peek().is_some() {
        batch.clear();
        for s in reader.by_ref().take(64) {
            batch.push(s?);
        }
        let obs = batch
            .iter()
            .map(|s| {
                Ok((
                    ModelObservation::new(size, &s.before)?,
                    ModelObservation::new(size, &s.after)?,
                ))
            })
            .collect::<Result<Vec<_>>>()?;
        for (p, s) in model.predict_batch(&obs)?.iter().zip(&batch) {
            counter.add(&p.discrete, &s.label);
            pairs += 1;
        }
    }
    Ok((pairs, (pairs > 0).then(|| counter.finish())))
}

fn print_summary(s: &Summary, dir: &Path) {
    println!(
        "round {}: {} actions ({} predicted, {} random fallbacks, {} failed), {} resets, toward {} goals of buffer {}",
        s.round,
        s.actions,
        s.predicted_actions,
        s.random_fallbacks,
        s.failed_actions,
        s.resets,
        s.goals.len(),
        s.goal_buffer
    );
    println!(
        "  store snapshot {} -> {}, shard set {} ({} train / {} val pairs), model {} {} from parent {}",
        s.snapshot_in,
        s.snapshot_out,
        s.shard_set.set_id,
        s.shard_set.train_samples,
        s.shard_set.val_samples,
        s.model.id,
        match s.train_mode {
            TrainMode::FineTune => "fine-tuned",
            TrainMode::Retrain => "retrained",
        },
        s.parent_model.id
    );
    let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
    println!("  goal  shape     actions  thumbnail distance before -> after (best)");
    for g in s.goals.iter().filter(|g| g.actions > 0) {
        println!(
            "  {:>4}  {:<8}  {:>7}  {} -> {} ({})",
            g.goal,
            g.label,
            g.actions,
            f(g.mean_before),
            f(g.mean_after),
            f(g.best_after)
        );
    }
    let acc = |a: &Option<Accuracy>| {
        a.as_ref().map_or_else(
            || "-".to_string(),
            |a| {
                format!(
                    "pick {:.1}%  θ {:.1}%  length {:.1}%",
                    100.0 * a.pick_exact,
                    100.0 * a.theta_exact,
                    100.0 * a.length_exact
                )
            },
        )
    };
    println!("  validation on the same {} pairs (exact):", s.validation.pairs);
    println!("    parent {}", acc(&s.validation.parent));
    println!("    new    {}", acc(&s.validation.model));
    println!("round {} finished: {}", s.round, dir.join(SUMMARY_FILE).display());
}

impl RoundState {
    fn load(dir: &Path) -> Result<Option<Self>> {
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

    fn save(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        write_atomic(&dir.join(STATE_FILE), &serde_json::to_vec_pretty(self)?)
    }

    fn next_step(&self) -> &'static str {
        match (&self.collected, &self.ingested, &self.sharded, &self.trained) {
            (None, ..) => "collecting",
            (_, None, ..) => "ingesting",
            (_, _, None, _) => "building shards",
            (_, _, _, None) => "training",
            _ => "summarising",
        }
    }
}

/// Writes `path` through a temporary file renamed over it.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// A model's id: the first 16 bytes of BLAKE3 over its weights file, as hex.
fn model_id(dir: &Path) -> Result<String> {
    let path = dir.join(ropeline_train::card::WEIGHTS_FILE);
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(blake3::hash(&bytes).to_hex()[..32].to_string())
}

/// The collector's policy, behind the `active.kill_after_actions` failpoint.
struct Failpoint<P> {
    inner: P,
    kill_after: Option<u64>,
    asked: u64,
}

impl<P> Failpoint<P> {
    fn new(inner: P) -> Self {
        let kill_after = std::env::var("ROPELINE_FAILPOINT")
            .ok()
            .and_then(|v| v.strip_prefix(KILL_FAILPOINT)?.strip_prefix(':')?.parse().ok());
        Self {
            inner,
            kill_after,
            asked: 0,
        }
    }
}

impl<P: Policy> Policy for Failpoint<P> {
    fn decide(&mut self, observation: &Observation<'_>) -> Decision {
        if self.kill_after == Some(self.asked) {
            eprintln!(
                "ropeline: failpoint {KILL_FAILPOINT} reached after {} actions, killing myself",
                self.asked
            );
            // SAFETY: sending a signal to this very process.
            unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
        }
        self.asked += 1;
        self.inner.decide(observation)
    }
}
