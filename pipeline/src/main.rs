use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use ropeline::config::Config;
use ropeline::{EXIT_ERROR, EXIT_LOCKED, Outcome, cmd, jobs};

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
    /// Run a scheduled job (ingest, index build, shard, train) without its lock (see README).
    #[arg(long, global = true)]
    no_lock: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// The episode store: init, info, check, snapshots, gc, synth.
    Store(cmd::store::Args),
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
    /// The scripted demonstrator's demonstrations (L, S, W, overhand knot) as image folders.
    Demo(cmd::eval::DemoArgs),
    /// Follow one demonstration step by step with one policy on a robot (the simulator by default).
    Imitate(cmd::eval::ImitateArgs),
    /// The paper's evaluation: four methods imitate every demonstration; writes the report.
    Eval(cmd::eval::EvalArgs),
    /// Redraw the report of a finished `ropeline eval` from its saved numbers and images.
    Report(cmd::eval::ReportArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(&cli.log);
    match run(cli) {
        Ok(outcome) => ExitCode::from(outcome.exit_code()),
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            let locked = e.downcast_ref::<jobs::Locked>().is_some();
            ExitCode::from(if locked { EXIT_LOCKED } else { EXIT_ERROR })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<Outcome> {
    let mut config = Config::load(cli.config.as_deref())?;
    if let Some(root) = cli.store {
        config.store.root = root;
    }
    match cli.command {
        Command::Store(args) => cmd::store::run(args, &config),
        Command::Sim(args) => cmd::sim::run(args).map(|()| Outcome::Success),
        Command::Collect(args) => cmd::collect::run(args).map(|()| Outcome::Success),
        Command::Ingest(args) => jobs::run("ingest", &config, cli.no_lock, || cmd::ingest::run(args, &config)),
        Command::Index(args) if matches!(args.command, cmd::index::IndexCommand::Build { .. }) => {
            jobs::run("index-build", &config, cli.no_lock, || cmd::index::run(args, &config))
        }
        Command::Index(args) => cmd::index::run(args, &config),
        Command::Shard(args) => jobs::run("shard", &config, cli.no_lock, || cmd::shard::run(args, &config)),
        Command::Train(args) => jobs::run("train", &config, cli.no_lock, || cmd::train::run_train(args, &config)),
        Command::Predict(args) => cmd::train::run_predict(args, &config),
        Command::ActiveRound(args) => {
            jobs::run("active-round", &config, cli.no_lock, || cmd::active::run(args, &config))
        }
        Command::Demo(args) => cmd::eval::run_demo(args),
        Command::Imitate(args) => cmd::eval::run_imitate(args, &config),
        Command::Eval(args) => cmd::eval::run_eval(args, &config),
        Command::Report(args) => cmd::eval::run_report(args),
    }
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
