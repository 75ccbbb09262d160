//! One world of the evaluation (a rope and a table): its demonstrations, robot nodes, runs and
//! summaries.

use std::path::Path;

use anyhow::{Context, Result};
use ropeline_collect::RecorderConfig;
use ropeline_collect::RobotClient;
use ropeline_eval::evaluate::{self, EvalConfig, RunOutcome};
use ropeline_eval::results::{KnotResult, PickCoupling, ShapeResult};
use ropeline_eval::{Demonstration, Shape, save_demo_folder};
use ropeline_index::baselines::TpsRpmPolicy;
use ropeline_schemas::policy::{Observation, Policy};
use ropeline_schemas::{ActionGrid, CameraCalibration};
use ropeline_vision::PickDecoding;

use crate::jobs::demo::{make_demos, sim_config};
use crate::jobs::policies::Learned;
use crate::progress;
use crate::simnode::{self, SimNode, SimNodeSpec};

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
}

pub(super) fn evaluate_world(methods: &[String], learned: &Learned, plan: &WorldPlan<'_>) -> Result<WorldRun> {
    let condition = format!("{}-{}", plan.rope, plan.table);
    // A rerun replaces this condition's demonstrations and logs, so none of the last run's remain
    // beside a report they no longer belong to.
    for sub in ["demos", "runs"] {
        let dir = plan.out.join(sub).join(&condition);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
    }
    let sim = sim_config(plan.rope, plan.table)?;
    let demos = make_demos(plan.shapes, plan.demos_per_shape as u64, &sim)?;
    for demo in &demos {
        let dir = plan.out.join("demos").join(&condition).join(&demo.id);
        save_demo_folder(demo, &dir).with_context(|| format!("writing {}", dir.display()))?;
    }
    let workers = plan
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
    let mut robots = start_robots(plan.rope, plan.table, workers, &plan.out.join("runs").join(&condition))?;
    let info = robots.clients[0].info()?;
    let segment = robots.clients[0].segment_config()?;
    let policies = learned.in_world(segment, info.calibration.clone(), &sim, plan.decoding);
    let methods = methods.iter().map(|m| policies.method(m)).collect::<Result<Vec<_>>>()?;
    let coupling = pick_coupling(policies.tps_rpm(), &demos)?;
    let specs = evaluate::plan_runs(&demos, methods.len(), &plan.cfg);
    let bar = progress::runs_bar(specs.len(), !plan.progress, &condition);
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
        coupling: Some(coupling),
    })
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
