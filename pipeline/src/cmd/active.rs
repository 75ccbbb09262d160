//! `ropeline active-round`: flags into an [`ActiveRoundJob`]; the round itself is
//! `crate::jobs::active`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use ropeline_schemas::bus::DEFAULT_ROBOT;

use crate::config::{Config, TrainKnobs};
use crate::jobs::active::{ActiveRoundJob, GoalsFrom, RoundOptions, Target, TrainMode, TrainOptions};

use crate::bus_args::KeySpaceArgs;
use crate::link_args::TlsArgs;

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
    /// Certificates for a robot behind TLS (--connect tls/HOST:PORT).
    #[command(flatten)]
    pub tls: TlsArgs,
    /// The robot's key space, for a robot on the bus (--connect).
    #[command(flatten)]
    pub key_space: KeySpaceArgs,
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

/// The round options the flags ask for.
fn round_options(args: &Args, config: &Config) -> Result<RoundOptions> {
    let target = if args.connect.is_empty() {
        Target::Simulator {
            rope: args.rope.clone(),
            table: args.table.clone(),
            width: args.width,
            height: args.height,
        }
    } else {
        let key_space = args.key_space.key_space(&config.robot)?;
        Target::Robot {
            connect: args.connect.clone(),
            tls: args.tls.files()?,
            key_space: key_space.name().to_owned(),
            domain_id: key_space.domain_id().unwrap_or(0),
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
    Ok(RoundOptions {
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

/// The job the flags describe.
pub fn job(args: &Args, config: &Config) -> Result<ActiveRoundJob> {
    Ok(ActiveRoundJob {
        round: args.round,
        rounds_dir: args.rounds_dir.clone(),
        base_model: args
            .model_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from(&config.train.model_dir)),
        options: round_options(args, config)?,
        progress: !args.no_progress,
    })
}
