//! The demo job: the scripted demonstrator's demonstrations as image folders, optionally recorded
//! as MCAP by replaying them on the simulator's robot node. Also what the evaluation and
//! imitation jobs make their scripted demonstrations with.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use ropeline_collect::RecorderConfig;
use ropeline_collect::RobotClient;
use ropeline_eval::{DemoConfig, Demonstration, Shape, demonstrate, save_demo_folder};
use ropeline_sim::{RopePreset, SimConfig, TablePreset};

use crate::Outcome;
use crate::jobs::{JobContext, JobReport};
use crate::simnode::{self, SimNodeSpec};

/// Which demonstrations to make, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoJob {
    pub shapes: Vec<Shape>,
    /// Demonstrations per shape, seeds `1..=count`.
    pub count: u64,
    pub rope: String,
    pub table: String,
    pub out: PathBuf,
    /// Also record each demonstration that has actions as `<out>/<id>.mcap`.
    pub mcap: bool,
}

/// The folders (and MCAP files) written, one per demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct DemosWritten {
    pub folders: Vec<PathBuf>,
    pub mcap: Vec<PathBuf>,
}

impl JobReport for DemosWritten {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

/// A shape by its name (case-insensitive): L, S, W or overhand_knot.
pub fn parse_shape(name: &str) -> Result<Shape> {
    Shape::ALL
        .into_iter()
        .find(|s| s.name().eq_ignore_ascii_case(name.trim()))
        .ok_or_else(|| anyhow!("unknown shape {name:?}; use L, S, W or overhand_knot"))
}

/// The simulator world of a rope and a table preset.
pub fn sim_config(rope: &str, table: &str) -> Result<SimConfig> {
    let r: RopePreset = rope.parse().map_err(|e| anyhow!("rope {rope:?}: {e}"))?;
    let t: TablePreset = table.parse().map_err(|e| anyhow!("table {table:?}: {e}"))?;
    Ok(SimConfig::preset(r, t))
}

/// Scripted demonstrations of `shapes`, seeds `1..=count`, in the given world, in that order.
/// Each is planned on its own world, so they are made side by side, one thread per core.
pub fn make_demos(shapes: &[Shape], count: u64, sim: &SimConfig) -> Result<Vec<Demonstration>> {
    let cfg = DemoConfig {
        sim: sim.clone(),
        ..DemoConfig::default()
    };
    let wanted: Vec<(Shape, u64)> = shapes
        .iter()
        .flat_map(|&shape| (1..=count).map(move |seed| (shape, seed)))
        .collect();
    let threads = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(wanted.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut made: Vec<Option<Result<Demonstration>>> = (0..wanted.len()).map(|_| None).collect();
    let slots = std::sync::Mutex::new(&mut made);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(shape, seed)) = wanted.get(i) else { break };
                    let demo =
                        demonstrate(shape, seed, &cfg).with_context(|| format!("demonstrating {shape} (seed {seed})"));
                    if let Ok(mut slots) = slots.lock() {
                        slots[i] = Some(demo);
                    }
                }
            });
        }
    });
    made.into_iter()
        .map(|d| d.unwrap_or_else(|| Err(anyhow!("a demonstration was never made (its thread stopped)"))))
        .collect()
}

pub fn run(job: &DemoJob, ctx: &JobContext) -> Result<DemosWritten> {
    let args = job;
    let shapes = &job.shapes;
    let sim = sim_config(&args.rope, &args.table)?;
    let demos = make_demos(shapes, args.count, &sim)?;
    let mut written = DemosWritten {
        folders: Vec::new(),
        mcap: Vec::new(),
    };
    for demo in &demos {
        let dir = args.out.join(&demo.id);
        save_demo_folder(demo, &dir).with_context(|| format!("writing {}", dir.display()))?;
        ctx.say(format!(
            "{}: {} images in {}",
            demo.id,
            demo.images.len(),
            dir.display()
        ));
        written.folders.push(dir);
    }
    if args.mcap {
        let mut spec = SimNodeSpec::new("demo", 0);
        spec.rope = args.rope.clone();
        spec.table = args.table.clone();
        let node = simnode::spawn(&spec)?;
        for demo in demos.iter().filter(|d| !d.actions.is_empty()) {
            let path = record_demo(demo, &node.endpoint, &args.out)?;
            ctx.say(format!("{}: recorded {}", demo.id, path.display()));
            written.mcap.push(path);
        }
        for demo in demos.iter().filter(|d| d.actions.is_empty()) {
            ctx.say(format!("{}: arranged by hand, no actions to replay; no MCAP", demo.id));
        }
    }
    Ok(written)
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
