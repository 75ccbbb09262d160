use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use ropeline::config::Config;
use ropeline::jobs::{self, JobContext, JobReport, RunOptions};
use ropeline::{EXIT_ERROR, EXIT_LOCKED, EXIT_USAGE, Outcome, UsageError, cmd};

/// ropeline: the data system for learning rope manipulation from a robot's own experience.
#[derive(Debug, Parser)]
#[command(name = "ropeline", version, about, long_about = None)]
struct Cli {
    /// Configuration file (default: ./ropeline.toml if present; see data/ropeline.toml).
    #[arg(long, global = true, env = "ROPELINE_CONFIG")]
    config: Option<PathBuf>,
    /// Store root, overriding `[store] root`: a directory or an object-store URL.
    #[arg(long, global = true)]
    store: Option<String>,
    /// Log filter, e.g. `info`, `debug`, `ropeline_store=trace`.
    #[arg(long, global = true, env = "ROPELINE_LOG", default_value = "warn,zenoh=error")]
    log: String,
    /// Run a scheduled job (ingest, index build, shard, train, active-round, nightly) without its lock (see docs/scheduled-jobs.md).
    #[arg(long, global = true)]
    no_lock: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// The episode store: init, info, check, snapshots, gc, synth.
    Store(cmd::store::Args),
    /// One read-only SQL query (DataFusion) over a snapshot's tables: episodes, transitions, frames.
    Sql(cmd::sql::Args),
    /// The rope simulator: `sim serve` runs it as a robot over Zenoh.
    Sim(cmd::sim::Args),
    /// Record robot interactions into MCAP logs (`--spawn-sim` starts the simulator too).
    Collect(cmd::collect::Args),
    /// Cut raw MCAP logs into episodes, transitions and segmented frames in the store.
    Ingest(cmd::ingest::Args),
    /// The nearest-neighbour index of the transitions: build, query.
    Index(cmd::index::Args),
    /// Cut a snapshot into shuffled, fixed-size training and validation shards for the inverse model.
    Shard(cmd::shard::Args),
    /// Train the inverse model on the latest snapshot's shards (built if missing), with its card.
    Train(cmd::train::TrainArgs),
    /// The action a trained model predicts between a current and a goal image.
    Predict(cmd::train::PredictArgs),
    /// One active-collection round: collect toward goal images with the model, ingest, shard, train.
    ActiveRound(cmd::active::Args),
    /// The scheduled chain: ingest -> index build (incremental) -> shard -> train, each a locked job.
    Nightly(cmd::nightly::Args),
    /// The scripted demonstrator's demonstrations (L, S, W, overhand knot) as image folders.
    Demo(cmd::eval::DemoArgs),
    /// Follow one demonstration step by step with one policy on a robot (the simulator by default).
    Imitate(cmd::eval::ImitateArgs),
    /// The paper's evaluation: four methods imitate every demonstration; writes the report.
    Eval(cmd::eval::EvalArgs),
    /// Redraw the report of a finished `ropeline eval` from its saved numbers and images.
    Report(cmd::eval::ReportArgs),
    /// The paper's experiment at its scale (or 1/--scale): collect, ingest, learning curve, active
    /// round, evaluation and report, as resumable stages.
    Reproduce(cmd::reproduce::Args),
    /// A snapshot in another tool's format: `export lerobot` writes a LeRobot v3.0 dataset.
    Export(cmd::export::Args),
}

fn main() -> ExitCode {
    keep_large_allocations();
    let cli = Cli::parse();
    init_logging(&cli.log);
    match run(cli) {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            if e.downcast_ref::<jobs::Locked>().is_some() {
                ExitCode::from(EXIT_LOCKED)
            } else if e.downcast_ref::<UsageError>().is_some() {
                ExitCode::from(EXIT_USAGE)
            } else {
                ExitCode::from(EXIT_ERROR)
            }
        }
    }
}

/// Training steps and ingest allocate and free buffers of tens of MB many times a second. glibc
/// hands any over its mmap threshold (which adapts up to 32 MiB) back to the kernel at once, and
/// the next allocation faults every page in again, zeroed: measured, a fifth of a `cpu`-preset
/// training's time went to the kernel (4.9 of 20 CPU-s over 4 epochs; 0.2 with this, the same
/// losses and peak memory). Served from the heap, and trimmed only past 1 GiB free, they keep
/// their pages. `ropeline-benchkit` sets the same for the benches.
fn keep_large_allocations() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters, here before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 512 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}

fn run(cli: Cli) -> anyhow::Result<Outcome> {
    let mut config = Config::load(cli.config.as_deref())?;
    if let Some(root) = cli.store {
        config.store.root = root;
    }
    let options = RunOptions { lock: !cli.no_lock };
    let config = &config;
    let shown = JobContext::detached();
    match cli.command {
        Command::Store(args) => cmd::store::run(args, config),
        Command::Export(args) => cmd::export::run(args, config),
        Command::Sql(args) => cmd::sql::run(args, config),
        Command::Sim(args) => cmd::sim::run(args).map(|()| Outcome::Success),
        Command::Collect(args) => {
            let summary =
                jobs::collect::run_robots(&cmd::collect::job(&args, &config.collect, &config.robot)?, args.robots)?;
            for line in jobs::collect::lines(&summary) {
                shown.say(line);
            }
            Ok(Outcome::Success)
        }
        Command::Ingest(args) => {
            let job = args.job();
            scheduled(&job.lock_name(), config, options, |c| {
                jobs::ingest::run(&job, config, c)
            })
        }
        Command::Index(args) => match args.command {
            cmd::index::IndexCommand::Build { incremental } => {
                let job = args.build_job(incremental);
                scheduled("index-build", config, options, |c| jobs::index::run(&job, config, c))
            }
            cmd::index::IndexCommand::Query { .. } => cmd::index::query(&args, config),
        },
        Command::Shard(args) => {
            let job = args.job(config)?;
            scheduled("shard", config, options, |c| jobs::shard::run(&job, config, c))
        }
        Command::Train(args) if args.family == jobs::family::Family::Spatial => {
            let job = args.spatial_job(config)?;
            scheduled("train", config, options, |c| jobs::train_spatial::run(&job, config, c))
        }
        Command::Train(args) => {
            let job = args.job(config)?;
            scheduled("train", config, options, |c| jobs::train::run(&job, config, c))
        }
        Command::Predict(args) => cmd::train::predict(args, config),
        Command::ActiveRound(args) => {
            let job = cmd::active::job(&args, config)?;
            scheduled("active-round", config, options, |c| jobs::active::run(&job, config, c))
        }
        Command::Nightly(args) => {
            let job = args.job(config, options);
            scheduled("nightly", config, options, |c| jobs::nightly::run(&job, config, c))
        }
        Command::Demo(args) => jobs::demo::run(&args.job()?, &shown).map(|r| r.outcome()),
        Command::Imitate(args) => jobs::imitate::run(&args.job(config)?, config, &shown).map(|r| r.outcome()),
        Command::Eval(args) => jobs::eval::run(&args.job(config)?, config, &shown).map(|r| r.outcome()),
        Command::Reproduce(args) => {
            let job = args.job()?;
            let run_config = jobs::reproduce::lock_config(config, &job.out);
            scheduled("reproduce", &run_config, options, |c| {
                jobs::reproduce::run(&job, config, c)
            })
        }
        Command::Report(args) => {
            let out = args.out.clone().unwrap_or_else(|| args.eval_dir.clone());
            let files = jobs::eval::redraw(&args.eval_dir, &out)?;
            shown.say(format!(
                "report: {} ({} figures)",
                files.html.display(),
                files.figures.len()
            ));
            Ok(Outcome::Success)
        }
    }
}

/// Runs a scheduled job under its lock, with its log and summary line.
fn scheduled<R: JobReport>(
    name: &str,
    config: &Config,
    options: RunOptions,
    work: impl FnOnce(&JobContext) -> anyhow::Result<R>,
) -> anyhow::Result<Outcome> {
    jobs::run(name, config, options, work).map(|run| run.report.outcome())
}

/// The error and its causes on one line, outermost first, without repeats.
fn one_line(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}

fn init_logging(filter: &str) {
    let filter =
        tracing_subscriber::EnvFilter::try_new(filter).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}
