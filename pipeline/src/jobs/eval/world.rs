//! One world of the evaluation (a rope and a table): its demonstrations, robot nodes, runs and
//! summaries.

use std::path::Path;
use std::sync::Mutex;

use anyhow::{Context, Result};
use ropeline_collect::RecorderConfig;
use ropeline_collect::RobotClient;
use ropeline_eval::evaluate::{self, EvalConfig, RunOutcome, RunSpec};
use ropeline_eval::journal::{JournalStart, RunJournal, RunKey};
use ropeline_eval::knot::PullConfig;
use ropeline_eval::knot_trials::{judge_knot_trials, knot_table, write_knot_trials};
use ropeline_eval::results::{KnotResult, PickCoupling, ShapeResult};
use ropeline_eval::{Demonstration, Shape, save_demo_folder};
use ropeline_index::baselines::TpsRpmPolicy;
use ropeline_schemas::policy::{Observation, Policy};
use ropeline_schemas::{ActionGrid, CameraCalibration};
use ropeline_vision::PickDecoding;

use crate::jobs::JobContext;
use crate::jobs::demo::{make_demos, sim_config};
use crate::jobs::policies::Learned;
use crate::progress;
use crate::simnode::{self, SimNode, SimNodeSpec};

/// Robot nodes for one world, and a recording client of each.
struct Robots {
    _nodes: Vec<SimNode>,
    clients: Vec<RobotClient>,
}

/// `log_suffix` names a resumed attempt's logs apart from the earlier attempts' beside them;
/// `log_suffix` is `None` when there is nothing to run, so nothing to record.
fn start_robots(rope: &str, table: &str, workers: usize, runs_dir: &Path, log_suffix: Option<&str>) -> Result<Robots> {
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
        if let Some(suffix) = log_suffix {
            client.record_to(RecorderConfig::new(runs_dir, format!("{robot}{suffix}")), 0)?;
        }
        nodes.push(node);
        clients.push(client);
    }
    Ok(Robots { _nodes: nodes, clients })
}

/// One world's evaluation: demonstrations, runs, summaries.
pub(super) struct WorldRun {
    pub demos: Vec<Demonstration>,
    pub outcomes: Vec<RunOutcome>,
    pub shapes: Vec<ShapeResult>,
    pub knot: Vec<KnotResult>,
    pub calibration: CameraCalibration,
    pub coupling: Option<PickCoupling>,
}

/// What to run in one world, and where its files go.
pub(super) struct WorldPlan<'a> {
    pub rope: &'a str,
    pub table: &'a str,
    pub shapes: &'a [Shape],
    pub cfg: EvalConfig,
    /// The evaluation's output folder (`demos/<condition>/`, `runs/<condition>/` under it).
    pub out: &'a Path,
    pub demos_per_shape: usize,
    pub workers: Option<usize>,
    pub progress: bool,
    pub decoding: PickDecoding,
    /// Drop the journal's runs rather than go on from them.
    pub fresh: bool,
    pub ctx: &'a JobContext,
}

pub(super) fn evaluate_world(names: &[String], learned: &Learned, plan: &WorldPlan<'_>) -> Result<WorldRun> {
    let condition = format!("{}-{}", plan.rope, plan.table);
    let sim = sim_config(plan.rope, plan.table)?;
    let demos = make_demos(plan.shapes, plan.demos_per_shape as u64, &sim)?;
    let (journal, log_suffix) = open_journal(&condition, names, learned, plan, &demos)?;
    for demo in &demos {
        let dir = plan.out.join("demos").join(&condition).join(&demo.id);
        save_demo_folder(demo, &dir).with_context(|| format!("writing {}", dir.display()))?;
    }
    let workers = plan
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let specs = evaluate::plan_runs(&demos, names.len(), &plan.cfg);
    let todo: Vec<RunSpec> = specs
        .iter()
        .copied()
        .filter(|&s| !journal.has(&RunKey::of(s, &demos, names)))
        .collect();
    let kept = specs.len() - todo.len();
    let runs_dir = plan.out.join("runs").join(&condition);
    let record = (!todo.is_empty()).then_some(log_suffix.as_str());
    let mut robots = start_robots(plan.rope, plan.table, workers, &runs_dir, record)?;
    let info = robots.clients[0].info()?;
    let segment = robots.clients[0].segment_config()?;
    let policies = learned
        .in_world(segment, info.calibration.clone(), &sim, plan.decoding)
        .with_ceilings(names);
    let methods = names.iter().map(|m| policies.method(m)).collect::<Result<Vec<_>>>()?;
    let coupling = pick_coupling(policies.tps_rpm(), &demos)?;
    let bar = progress::runs_bar(specs.len(), !plan.progress, &condition);
    bar.set_position(kept as u64);
    let unkept = Mutex::new(Vec::new());
    evaluate::run_all(
        &mut robots.clients,
        &demos,
        &methods,
        &todo,
        &plan.cfg,
        &|outcome, done, _| {
            let key = RunKey::of(outcome.spec, &demos, names);
            if let Err(e) = journal.append(&key, &outcome.result, demos[outcome.spec.demo].image_size) {
                unkept.lock().unwrap_or_else(|p| p.into_inner()).push(e);
            }
            bar.set_position((kept + done) as u64)
        },
    );
    bar.finish_and_clear();
    if record.is_some() {
        for client in &mut robots.clients {
            client.finish_recording()?;
        }
    }
    if let Some(e) = unkept
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .next()
    {
        return Err(e).context("keeping a finished run in the evaluation's journal (the runs kept before it stay)");
    }
    // Read back from the journal whether they ran now or before, so a resumed evaluation
    // summarises exactly what an uninterrupted one would.
    let outcomes = journal.outcomes(&specs, &demos, names)?;
    report_failures(&condition, &outcomes);
    let knot_trials = judge_knot_trials(&methods, &outcomes, &demos, &sim, &PullConfig::default());
    let records_path = plan.out.join("knot_trials").join(format!("{condition}.json"));
    write_knot_trials(&records_path, &knot_trials)?;
    Ok(WorldRun {
        shapes: evaluate::summarise(&demos, &methods, &outcomes),
        knot: knot_table(&methods, &knot_trials),
        demos,
        outcomes,
        calibration: info.calibration,
        coupling: Some(coupling),
    })
}

/// The world's run journal, and the suffix that names this attempt's logs apart from earlier
/// ones. Not resuming (no journal, one made with something else, or `--fresh`), the world's
/// demonstrations and logs are cleared, so none of an earlier evaluation's remain beside a report
/// they do not belong to.
fn open_journal(
    condition: &str,
    names: &[String],
    learned: &Learned,
    plan: &WorldPlan<'_>,
    demos: &[Demonstration],
) -> Result<(RunJournal, String)> {
    let path = plan.out.join("journal").join(format!("{condition}.jsonl"));
    if plan.fresh && path.exists() {
        std::fs::remove_file(&path).with_context(|| format!("removing {}", path.display()))?;
        plan.ctx.say(format!(
            "  {condition}: --fresh: dropped the runs kept in {}",
            path.display()
        ));
    }
    let (journal, start) = RunJournal::open(&path, &made_with(condition, names, learned, plan, demos))?;
    match &start {
        JournalStart::Resumed { runs } => {
            plan.ctx.say(format!(
                "  {condition}: resuming from {} ({runs} runs kept)",
                path.display()
            ));
            return Ok((journal, format!("-resumed-{}", unix_seconds())));
        }
        JournalStart::Replaced { reason, kept_as } => plan.ctx.say(format!(
            "  {condition}: not resuming {} ({reason}); starting afresh, its runs kept in {}",
            path.display(),
            kept_as.display()
        )),
        JournalStart::New => {}
    }
    for sub in ["demos", "runs"] {
        let dir = plan.out.join(sub).join(condition);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
    }
    Ok((journal, String::new()))
}

/// What one world's runs are made with: a journal made with anything else is not resumed.
/// The demonstrations are identified by their content, so a change to the demonstrator or the
/// simulator's world shows.
fn made_with(
    condition: &str,
    methods: &[String],
    learned: &Learned,
    plan: &WorldPlan<'_>,
    demos: &[Demonstration],
) -> serde_json::Value {
    let demos: Vec<serde_json::Value> = demos
        .iter()
        .map(|d| {
            let mut hash = blake3::Hasher::new();
            for image in &d.images {
                hash.update(image);
            }
            serde_json::json!({ "id": d.id, "images": hash.finalize().to_hex().to_string() })
        })
        .collect();
    serde_json::json!({
        "condition": condition,
        "methods": methods,
        "models": learned.identity(),
        "settings": format!("{:?}", plan.cfg),
        "decoding": format!("{:?}", plan.decoding),
        "demos": demos,
    })
}

fn unix_seconds() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// The TPS-RPM baseline shown each demonstration step's own image pair, against what the
/// demonstrator did: how often its pick lands within one grid cell of the demonstrator's.
fn pick_coupling(tps: &TpsRpmPolicy, demos: &[Demonstration]) -> Result<PickCoupling> {
    let mut coupling = PickCoupling {
        steps: 0,
        within_one_cell: 0,
    };
    for demo in demos {
        let grid = ActionGrid::new(demo.image_size);
        for (t, action) in demo.actions.iter().enumerate() {
            let current = Observation::new(demo.image_size, &demo.images[t])?;
            let goal = Observation::new(demo.image_size, &demo.images[t + 1])?;
            let theirs = tps
                .act(&current, &goal)
                .with_context(|| format!("the TPS-RPM baseline on {} step {}", demo.id, t + 1))?;
            let (a, b) = (grid.pick_class(action.pick())?, grid.pick_class(theirs.pick())?);
            coupling.steps += 1;
            coupling.within_one_cell += usize::from(a.cell_distance(b) <= 1);
        }
    }
    Ok(coupling)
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
