//! The ingest job: raw MCAP logs (local files, folders or object-store URLs) into the episode store.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use ropeline_ingest::{IngestOptions, Partition, Progress, RunReport, ingest};
use ropeline_store::Store;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::{JobContext, JobReport};
use crate::progress;

/// What to ingest.
#[derive(Debug, Clone, PartialEq)]
pub struct IngestJob {
    /// Log files, folders searched recursively for `*.mcap` and rosbag2 bag folders, or
    /// object-store URLs.
    pub inputs: Vec<String>,
    /// Re-ingest sources already in the store, replacing their rows.
    pub force: bool,
    /// Where to write the machine-readable JSON report.
    pub report: Option<PathBuf>,
    pub progress: bool,
    /// Only the files whose content hash falls in this part (`--partition i/n`).
    pub partition: Option<Partition>,
    /// `--ros2-*` flags over `[ingest.ros2]`.
    pub ros2: Ros2Overrides,
}

/// The `[ingest.ros2]` keys a command line can set for one run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Ros2Overrides {
    pub rgb_topic: Option<String>,
    pub depth_topic: Option<String>,
    pub camera_info_topic: Option<String>,
    pub action_topic: Option<String>,
    pub table_to_image: Option<[[f64; 3]; 3]>,
    pub settle_s: Option<f64>,
}

impl Ros2Overrides {
    /// `config` with these keys replaced.
    pub fn apply(&self, config: &mut ropeline_ingest::ros2::Ros2Config) {
        let set = |key: &mut String, v: &Option<String>| {
            if let Some(v) = v {
                key.clone_from(v);
            }
        };
        set(&mut config.rgb_topic, &self.rgb_topic);
        set(&mut config.depth_topic, &self.depth_topic);
        set(&mut config.camera_info_topic, &self.camera_info_topic);
        set(&mut config.action_topic, &self.action_topic);
        if let Some(h) = self.table_to_image {
            config.table_to_image = h;
        }
        if let Some(s) = self.settle_s {
            config.settle_s = s;
        }
    }
}

impl IngestJob {
    /// The job's lock name: each part has its own, so the parts of one partitioned ingest run
    /// side by side while a second run of the same part is refused.
    pub fn lock_name(&self) -> String {
        match self.partition {
            None => "ingest".into(),
            Some(p) => format!("ingest-part-{}-of-{}", p.index(), p.count()),
        }
    }
}

/// The ingest run's report; damage is [`Outcome::ProblemsFound`] (exit 3).
#[derive(Debug)]
pub struct IngestOutput {
    pub report: RunReport,
    /// The store's latest snapshot after the run.
    pub snapshot: u64,
}

impl JobReport for IngestOutput {
    fn outcome(&self) -> Outcome {
        if self.report.any_damage() {
            Outcome::ProblemsFound
        } else {
            Outcome::Success
        }
    }
}

/// Ingests `job.inputs` into `config`'s store (created if missing).
pub fn run(job: &IngestJob, config: &Config, ctx: &JobContext) -> Result<IngestOutput> {
    let root = &config.store.root;
    let store = Store::open_or_init(root)
        .with_context(|| format!("opening store {root}"))?
        .with_write_options(config.store.write_options());
    let mut ingest_config = config.ingest.clone();
    job.ros2.apply(&mut ingest_config.ros2);
    let opts = IngestOptions {
        config: ingest_config,
        force: job.force,
        commit_retries: config.store.commit_retries,
    };
    // Remote logs are copied to a local spool first: ingest streams local files.
    let spool = tempfile::tempdir().context("creating a spool directory for remote logs")?;
    let inputs = local_inputs(&job.inputs, spool.path())?;
    let inputs = match job.partition {
        None => inputs,
        Some(part) => {
            let (mine, all) = files_of_part(&inputs, part)?;
            ctx.say(format!("partition {part}: {} of the {all} log(s)", mine.len()));
            if mine.is_empty() {
                let report = RunReport {
                    store: store.root().to_string(),
                    ..RunReport::default()
                };
                write_report(job, &report)?;
                return Ok(IngestOutput {
                    snapshot: store.latest()?.0,
                    report,
                });
            }
            mine
        }
    };
    let counters = Progress::default();
    let report = progress::ingest_bar(&counters, job.progress, || ingest(&store, &inputs, &opts, &counters))?;
    write_report(job, &report)?;
    print_problems(&report);
    ctx.say(report.human_summary());
    Ok(IngestOutput {
        snapshot: store.latest_snapshot()?.id().0,
        report,
    })
}

fn write_report(job: &IngestJob, report: &RunReport) -> Result<()> {
    if let Some(path) = &job.report {
        std::fs::write(path, report.to_json()).with_context(|| format!("writing the report to {}", path.display()))?;
    }
    Ok(())
}

/// The logs under `inputs` whose content hash falls in `part`, and how many logs there are. A
/// rosbag2 bag folder goes whole to the part of its first split file. A log that cannot be read
/// to hash it, or a bag folder that cannot be read, goes to part 0, whose ingest reports it (once).
fn files_of_part(inputs: &[PathBuf], part: Partition) -> Result<(Vec<PathBuf>, usize)> {
    use ropeline_ingest::discover::{Input, discover, hash_file};
    let found = discover(inputs)?;
    let mut mine = Vec::new();
    for input in &found {
        let first = match input {
            Input::File(f) => Some(f),
            Input::Bag(b) => b.files.first(),
            Input::BadBag { .. } => None,
        };
        let in_part = match first.map(|f| hash_file(f)) {
            Some(Ok(hash)) => part.contains(&hash),
            _ => part.index() == 0,
        };
        if in_part {
            mine.push(input.path().to_path_buf());
        }
    }
    Ok((mine, found.len()))
}

fn local_inputs(inputs: &[String], spool: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for (i, input) in inputs.iter().enumerate() {
        if input.contains("://") {
            let dir = spool.join(i.to_string());
            out.extend(
                ropeline_store::fetch::local_inputs(input, ".mcap", &dir)
                    .with_context(|| format!("fetching the logs at {input}"))?,
            );
        } else {
            out.push(PathBuf::from(input));
        }
    }
    Ok(out)
}

/// Each file's problems on stderr, where a person watching the run sees them.
fn print_problems(report: &RunReport) {
    for f in &report.files {
        for d in &f.damage {
            // A bag folder's problems name the split file their offset is in.
            let at = d
                .file
                .as_ref()
                .map_or_else(|| f.path.clone(), |file| format!("{}/{file}", f.path));
            eprintln!("{at}: offset {}: {:?}: {}", d.offset, d.kind, d.message);
        }
        let listed = f.damage.len() as u64;
        if f.damage_total() > listed {
            eprintln!(
                "{}: ... and {} more problems (see --report)",
                f.path,
                f.damage_total() - listed
            );
        }
        if let Some(note) = &f.note {
            eprintln!("{}: {:?}: {note}", f.path, f.status);
        }
    }
}
