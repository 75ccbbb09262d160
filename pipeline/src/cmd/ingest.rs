//! `ropeline ingest <files|folders>...`: raw MCAP logs into the episode store.
//!
//! Exit status:
//! - 0: every file was ingested cleanly or skipped (already in the store).
//! - 3: some files were damaged (truncated, corrupt chunks, bad messages, ...) or unreadable;
//!   everything recoverable was ingested and committed, and the report lists each problem with
//!   its file and byte offset.
//! - 1: an error stopped the run (bad arguments, unusable store, failed commit); nothing of the
//!   group being ingested was committed, and a rerun resumes.
//! - 2: usage error.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use ropeline_ingest::{IngestOptions, Progress, RunReport, ingest};
use ropeline_store::Store;

use crate::Outcome;
use crate::config::Config;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// MCAP log files, folders searched recursively for `*.mcap`, or object-store URLs of a log
    /// or of a prefix holding logs (`file:///…`, `memory://…`; cloud schemes in a cloud build).
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Re-ingest sources already in the store, replacing their rows.
    #[arg(long)]
    pub force: bool,
    /// Write the machine-readable JSON report of the run here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

pub fn run(args: Args, config: &Config) -> Result<Outcome> {
    let root = &config.store.root;
    let store = Store::open_or_init(root)
        .with_context(|| format!("opening store {root}"))?
        .with_write_options(config.store.write_options());
    let opts = IngestOptions {
        config: config.ingest.clone(),
        force: args.force,
        commit_retries: config.store.commit_retries,
    };
    // Remote logs are copied to a local spool first: ingest streams local files.
    let spool = tempfile::tempdir().context("creating a spool directory for remote logs")?;
    let inputs = local_inputs(&args.inputs, spool.path())?;
    let progress = Progress::default();
    let report = with_progress(&progress, !args.no_progress, || {
        ingest(&store, &inputs, &opts, &progress)
    })?;
    if let Some(path) = &args.report {
        std::fs::write(path, report.to_json()).with_context(|| format!("writing the report to {}", path.display()))?;
    }
    print_problems(&report);
    println!("{}", report.human_summary());
    Ok(if report.any_damage() {
        Outcome::ProblemsFound
    } else {
        Outcome::Success
    })
}

fn local_inputs(inputs: &[String], spool: &std::path::Path) -> Result<Vec<PathBuf>> {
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

fn print_problems(report: &RunReport) {
    for f in &report.files {
        for d in &f.damage {
            eprintln!("{}: offset {}: {:?}: {}", f.path, d.offset, d.kind, d.message);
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

/// Runs `work` while a bar shows MB/s, transitions/s and the ETA from the shared counters.
fn with_progress<T>(progress: &Progress, show: bool, work: impl FnOnce() -> T) -> T {
    if !show {
        return work();
    }
    let bar = ProgressBar::new(0);
    let template = "ingest [{bar:30}] {binary_bytes}/{binary_total_bytes} {binary_bytes_per_sec} eta {eta} {msg}";
    if let Ok(style) = ProgressStyle::with_template(template) {
        bar.set_style(style.progress_chars("=> "));
    }
    let started = Instant::now();
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            while !done.load(Ordering::Relaxed) {
                bar.set_length(progress.total_bytes.load(Ordering::Relaxed));
                bar.set_position(progress.bytes.load(Ordering::Relaxed));
                let t = progress.transitions.load(Ordering::Relaxed);
                let rate = t as f64 / started.elapsed().as_secs_f64().max(1e-3);
                bar.set_message(format!("| {t} transitions, {rate:.0}/s"));
                std::thread::sleep(Duration::from_millis(100));
            }
            bar.finish_and_clear();
        });
        let out = work();
        done.store(true, Ordering::Relaxed);
        out
    })
}
