//! The steps of an active round: pin a plan, collect, ingest, shard, train.

use std::path::Path;

use anyhow::{Context, Result, bail};
use ropeline_active::{GoalBuffer, GoalDirectedPolicy, GoalSource};
use ropeline_collect::{CollectConfig, Controller, Decision, FrameView, RecorderConfig};
use ropeline_schemas::Split;
use ropeline_schemas::bus::KeySpace;
use ropeline_shard::ShardConfig;
use ropeline_sim::{RopePreset, SimConfig, TablePreset};
use ropeline_train::InverseModel;

use super::layout::RoundLayout;
use super::options::{GoalsFrom, RoundOptions, Target, TrainMode};
use super::state::{Collected, Ingested, Plan, RoundState, STATE_FILE, Sharded, Trained};
use crate::Outcome;
use crate::config::{Config, TrainKnobs, TrainOverrides};
use crate::jobs::ingest::IngestJob;
use crate::jobs::train::TrainJob;
use crate::jobs::{self, JobContext, JobReport, open_store};
use crate::simnode::{self, SimNodeSpec};

/// The failpoint that kills the process part way through the collection.
pub const KILL_FAILPOINT: &str = "active.kill_after_actions";

/// Loads round `k`'s state, or pins a new plan: the parent model, the latest snapshot, the goals.
pub(super) fn start_or_resume(
    layout: &RoundLayout,
    config: &Config,
    k: u32,
    options: RoundOptions,
    ctx: &JobContext,
) -> Result<RoundState> {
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
        ctx.say(format!("resuming round {k} ({})", state.next_step()));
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
    let store = open_store(root)?;
    let snapshot_in = store.latest_snapshot()?.id().0;
    let goals = resolve_goals(&options, &layout.goals, ctx)?;
    let plan = Plan {
        round: k,
        parent_model_id: model_id(&parent)?,
        parent_model_dir: parent.display().to_string(),
        snapshot_in,
        goal_buffer_id: goals.id().to_owned(),
        goal_buffer_dir: layout.goals.join(goals.id()).display().to_string(),
        options,
    };
    let state = RoundState::new(plan);
    state.save(&dir)?;
    ctx.say(format!(
        "round {k}: parent model {} ({}), store snapshot {snapshot_in}, goal buffer {} ({} images)",
        state.plan.parent_model_id,
        parent.display(),
        goals.id(),
        goals.len()
    ));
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

/// The goal buffer the options ask for, saved under `goals_dir`: a user's folder, or the
/// simulator's buffer for this count, seed and world (generated the first time only).
fn resolve_goals(options: &RoundOptions, goals_dir: &Path, ctx: &JobContext) -> Result<GoalBuffer> {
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
                    ctx.say(format!("arranging {count} goals in the simulator (seed {seed})"));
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
/// The log rotates after `rotate_bytes` of messages.
pub(super) fn collect(
    state: &RoundState,
    dir: &Path,
    progress: bool,
    rotate_bytes: u64,
    ctx: &JobContext,
) -> Result<Collected> {
    let plan = &state.plan;
    let (raw, partial) = (dir.join("raw"), dir.join("raw.partial"));
    for d in [&raw, &partial] {
        if d.exists() {
            ctx.say(format!("discarding the unfinished collection in {}", d.display()));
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
    recorder.rotate_bytes = Some(rotate_bytes);
    let mut cc = CollectConfig::new(connect, &o.robot, recorder);
    cc.actions = o.actions;
    cc.seed = seed;
    cc.reset_every = o.reset_every;
    cc.round = plan.round;
    cc.progress = progress;
    if let Target::Robot {
        tls,
        key_space,
        domain_id,
        ..
    } = &o.target
    {
        cc.tls = tls.clone();
        cc.key_space =
            KeySpace::from_name(key_space, *domain_id).map_err(|e| anyhow::anyhow!("the round's robot: {e}"))?;
    }
    let mut policy = Failpoint::new(GoalDirectedPolicy::new(model, goals, seed, o.actions_per_goal));
    let stop = crate::jobs::collect::stop_on_signals()?;
    let summary = ropeline_collect::collect(cc, &mut policy, &stop).context("collecting the round's actions")?;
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
        Target::Robot { connect, .. } => Ok((None, connect.clone())),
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

/// Ingests `raw/` (logs already in the store are skipped) and returns the snapshot after it.
pub(super) fn ingest(dir: &Path, config: &Config, progress: bool, ctx: &JobContext) -> Result<Ingested> {
    let job = IngestJob {
        inputs: vec![dir.join("raw").display().to_string()],
        force: false,
        report: Some(dir.join("ingest-report.json")),
        progress,
        partition: None,
        ros2: Default::default(),
    };
    let out = jobs::ingest::run(&job, config, ctx)?;
    if out.outcome() != Outcome::Success {
        bail!(
            "ingest found damage in this round's logs (see {}); remove the round's raw/ and state.json to collect again",
            dir.join("ingest-report.json").display()
        );
    }
    Ok(Ingested {
        snapshot_out: out.snapshot,
    })
}

/// The next model's stream preset and input size: the parent's to fine-tune (its weights only fit
/// that shape), else `--model` or `[train]` (with `[train] input_size` where set).
/// The next model's preset, input side and bin offsets where they are not `[train]`'s: a
/// fine-tuned model keeps its parent's shape, a retrained one takes the round's knobs.
fn next_model(state: &RoundState, config: &Config) -> Result<(String, Option<u32>, Option<bool>)> {
    let t = &state.plan.options.train;
    Ok(match t.mode {
        TrainMode::FineTune => {
            let parent = InverseModel::load(Path::new(&state.plan.parent_model_dir))?;
            let model = &parent.card().model;
            (model.name.clone(), Some(model.input_size), Some(model.bin_offsets))
        }
        TrainMode::Retrain => (
            t.knobs.model.clone().unwrap_or_else(|| config.train.model.clone()),
            None,
            t.knobs.bin_offsets,
        ),
    })
}

/// The shard set of the round's output snapshot, at the next model's input size.
pub(super) fn shard(state: &RoundState, config: &Config, ingested: &Ingested, ctx: &JobContext) -> Result<Sharded> {
    let (preset, input_size, bin_offsets) = next_model(state, config)?;
    let overrides = TrainOverrides {
        knobs: TrainKnobs {
            model: Some(preset),
            bin_offsets,
            ..TrainKnobs::default()
        },
        input_size,
        ..TrainOverrides::default()
    };
    let model = config.train.train_config(&overrides)?.model;
    let cfg = ShardConfig {
        input_size: model.input_size,
        ..config.shard.shard_config()
    };
    let root = &config.store.root;
    let store = open_store(root)?;
    let shards_root = jobs::shard::shards_root(root, None)?;
    let set = jobs::shard::ensure(&store, Some(ingested.snapshot_out), &cfg, &shards_root)?.set;
    ctx.say(format!(
        "shard set {} of snapshot {}: {} train / {} val pairs",
        set.id(),
        ingested.snapshot_out,
        set.samples(Split::Train),
        set.samples(Split::Val)
    ));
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
pub(super) fn train(
    state: &RoundState,
    dir: &Path,
    config: &Config,
    ingested: &Ingested,
    ctx: &JobContext,
) -> Result<Trained> {
    let plan = &state.plan;
    let t = &plan.options.train;
    let model_dir = dir.join("model");
    let init_weights = match t.mode {
        TrainMode::FineTune => Some(Path::new(&plan.parent_model_dir).join(ropeline_train::card::WEIGHTS_FILE)),
        TrainMode::Retrain => None,
    };
    let (preset, input_size, bin_offsets) = next_model(state, config)?;
    let overrides = TrainOverrides {
        knobs: TrainKnobs {
            model: Some(preset),
            bin_offsets,
            ..t.knobs.clone()
        },
        init_weights,
        input_size,
        ..TrainOverrides::default()
    };
    // Fine-tuning starts from a model trained on this task: nothing to keep frozen.
    let mut section = config.train.clone();
    section.freeze_stream_steps = 0;
    let job = TrainJob {
        model_dir: model_dir.clone(),
        train: section.train_config(&overrides)?,
        shard_dir: None,
        snapshot: Some(ingested.snapshot_out),
        max_minutes: None,
        baseline: !t.no_baseline,
    };
    jobs::train::run(&job, config, ctx)?;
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

/// A model's id: the first 16 bytes of BLAKE3 over its weights file, as hex.
pub(super) fn model_id(dir: &Path) -> Result<String> {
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

impl<P: Controller> Controller for Failpoint<P> {
    fn decide(&mut self, view: &FrameView<'_>) -> Decision {
        if self.kill_after == Some(self.asked) {
            eprintln!(
                "ropeline: failpoint {KILL_FAILPOINT} reached after {} actions, killing myself",
                self.asked
            );
            // SAFETY: sending a signal to this very process.
            unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
        }
        self.asked += 1;
        self.inner.decide(view)
    }
}
