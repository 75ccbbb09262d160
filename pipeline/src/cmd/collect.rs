//! `ropeline collect`: flags into a [`CollectJob`] (`crate::jobs::collect`).

use std::path::PathBuf;
use std::time::Duration;

use ropeline_collect::{CollectConfig, Compression, RecorderConfig};
use ropeline_schemas::bus::{DEFAULT_ROBOT, KeySpace};
use ropeline_schemas::link::DEFAULT_ENDPOINT;
use ropeline_vision::{SegmentConfig, TableColour};

use crate::bus_args::KeySpaceArgs;
use crate::config::{CollectSection, RobotSection};
use crate::jobs::collect::{CollectJob, PolicyKind, RobotTarget};
use crate::simnode::SimNodeSpec;

use crate::link_args::TlsArgs;

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Zenoh endpoint of the robot (repeatable). Ignored with --spawn-sim.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub connect: Vec<String>,
    /// Certificates for a robot behind TLS (--connect tls/HOST:PORT).
    #[command(flatten)]
    pub tls: TlsArgs,
    #[arg(long, default_value = DEFAULT_ROBOT)]
    pub robot: String,
    /// Actions to complete.
    #[arg(long, default_value_t = 100)]
    pub actions: u64,
    /// Policy seed (and world seed with --spawn-sim unless --sim-seed is given).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory for the MCAP logs.
    #[arg(long, default_value = "data/generated/raw")]
    pub out: PathBuf,
    /// Rope preset: red, white_jute, black_cotton (for --spawn-sim and segmentation).
    #[arg(long)]
    pub rope: Option<String>,
    /// Table preset: green, white.
    #[arg(long)]
    pub table: Option<String>,
    /// Start a new log file after this many MiB of messages (default: `[collect] rotate_mb`, 1024).
    #[arg(long)]
    pub rotate_mb: Option<u64>,
    /// Start a new log file after this many hours of robot time.
    #[arg(long)]
    pub rotate_robot_hours: Option<f64>,
    /// Chunk compression: lz4, zstd or none.
    #[arg(long, default_value = "lz4")]
    pub compression: Compression,
    /// MCAP chunk size, MiB.
    #[arg(long, default_value_t = 8)]
    pub chunk_mb: u64,
    #[arg(long, value_enum, default_value = "random")]
    pub policy: PolicyKind,
    /// Reset after this many actions.
    #[arg(long, default_value_t = 50)]
    pub reset_every: u64,
    /// Seconds an execute may take before the robot counts as silent.
    #[arg(long, default_value_t = 60.0)]
    pub reply_timeout_s: f64,
    /// Seconds to wait for a silent robot before giving up.
    #[arg(long, default_value_t = 300.0)]
    pub robot_wait_s: f64,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Start `ropeline sim serve` as a child process on a free loopback port, and stop it after.
    #[arg(long)]
    pub spawn_sim: bool,
    /// With --spawn-sim: simulated robots side by side, one process each (robot i has seed
    /// --seed + i and its own logs); --actions is shared out among them.
    #[arg(long, default_value_t = 1)]
    pub robots: usize,
    /// World seed for --spawn-sim (default: --seed).
    #[arg(long)]
    pub sim_seed: Option<u64>,
    /// Image width for --spawn-sim.
    #[arg(long, default_value_t = 240)]
    pub width: u32,
    /// Image height for --spawn-sim.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Frame rate (per second of robot time) for --spawn-sim.
    #[arg(long, default_value_t = 1.0)]
    pub frame_rate_hz: f64,
    /// A SimConfig JSON file for --spawn-sim.
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// The robot's key space (with --spawn-sim, the one the simulator serves).
    #[command(flatten)]
    pub key_space: KeySpaceArgs,
}

/// The job the flags describe, with `config`'s `[collect]` settings where no flag is given.
pub fn job(args: &Args, config: &CollectSection, robot: &RobotSection) -> anyhow::Result<CollectJob> {
    let key_space = args.key_space.key_space(robot)?;
    let robot = if args.spawn_sim {
        RobotTarget::Spawn(sim_spec(args, key_space))
    } else {
        RobotTarget::Connect(args.connect.clone())
    };
    Ok(CollectJob {
        config: CollectConfig {
            key_space,
            ..collect_config(args, config)?
        },
        robot,
        policy: args.policy,
        seed: args.seed,
    })
}

fn collect_config(args: &Args, section: &CollectSection) -> anyhow::Result<CollectConfig> {
    let mut recorder = RecorderConfig::new(&args.out, format!("{}-s{}", args.robot, args.seed));
    recorder.compression = args.compression;
    recorder.chunk_bytes = args.chunk_mb.max(1) << 20;
    recorder.rotate_bytes = Some(match args.rotate_mb {
        Some(mb) => mb.max(1) << 20,
        None => section.rotate_bytes(),
    });
    recorder.rotate_log_ns = args.rotate_robot_hours.map(|h| (h * 3.6e12) as u64);
    let mut config = CollectConfig::new(Vec::new(), &args.robot, recorder);
    if !args.spawn_sim {
        config.tls = args.tls.files()?;
    }
    config.actions = args.actions;
    config.seed = args.seed;
    config.reset_every = args.reset_every.max(1);
    config.reply_timeout = Duration::from_secs_f64(args.reply_timeout_s.max(0.1));
    config.robot_wait = Duration::from_secs_f64(args.robot_wait_s.max(0.0));
    config.progress = !args.no_progress;
    if let Some(rope) = &args.rope {
        let rope = rope.parse().map_err(|e| anyhow::anyhow!("--rope: {e}"))?;
        let table = match &args.table {
            Some(t) => t.parse().map_err(|e| anyhow::anyhow!("--table: {e}"))?,
            None => TableColour::Green,
        };
        config.segment = Some(SegmentConfig::for_presets(rope, table));
    }
    Ok(config)
}

fn sim_spec(args: &Args, key_space: KeySpace) -> SimNodeSpec {
    SimNodeSpec {
        robot: args.robot.clone(),
        seed: args.sim_seed.unwrap_or(args.seed),
        rope: args.rope.clone().unwrap_or_else(|| "red".into()),
        table: args.table.clone().unwrap_or_else(|| "green".into()),
        width: args.width,
        height: args.height,
        frame_rate_hz: args.frame_rate_hz,
        sim_config: args.sim_config.clone(),
        key_space,
    }
}
