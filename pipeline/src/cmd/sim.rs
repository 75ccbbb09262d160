//! `ropeline sim serve`: the rope simulator as a robot on the Zenoh bus.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use ropeline_robot::{NodeConfig, RobotNode};
use ropeline_schemas::bus::{DEFAULT_ROBOT, KeySpace};
use ropeline_schemas::link::{AccessControl, DEFAULT_ENDPOINT};
use ropeline_sim::{RopePreset, RopeWorld, SimConfig, TablePreset};

use crate::bus_args::KeySpaceArgs;
use crate::config::RobotSection;
use crate::link_args::{TlsArgs, read_acl_file};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: SimCommand,
}

#[derive(Debug, clap::Subcommand)]
pub enum SimCommand {
    /// Serve the simulator as a robot: camera frames, state and events, execute/reset queries.
    Serve(ServeArgs),
}

#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Zenoh endpoint to listen on (repeatable). Keep it on loopback unless TLS and access control
    /// are configured (then tls/HOST:PORT); a plain endpoint off loopback is warned about.
    #[arg(long, default_value = DEFAULT_ENDPOINT)]
    pub listen: Vec<String>,
    #[command(flatten)]
    pub tls: TlsArgs,
    /// Only peers whose TLS certificate has this common name may use the robot (repeatable; needs
    /// the --tls-* flags). Everyone else's messages are dropped.
    #[arg(long, conflicts_with = "acl")]
    pub allow_client: Vec<String>,
    /// Zenoh's own access-control rules, a JSON5 file holding its `access_control` section.
    #[arg(long)]
    pub acl: Option<PathBuf>,
    /// Robot name: the `<robot>` chunk of every key.
    #[arg(long, default_value = DEFAULT_ROBOT)]
    pub robot: String,
    /// World seed: the same seed and actions give the same images.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rope preset: red, white_jute, black_cotton.
    #[arg(long, default_value = "red")]
    pub rope: String,
    /// Table preset: green, white.
    #[arg(long, default_value = "green")]
    pub table: String,
    /// Camera frames per second of robot time (plus one before and one after each action).
    #[arg(long, default_value_t = 1.0)]
    pub frame_rate_hz: f64,
    /// Robot state messages per second of robot time.
    #[arg(long, default_value_t = 10.0)]
    pub state_rate_hz: f64,
    /// Camera image width, pixels.
    #[arg(long, default_value_t = 240)]
    pub width: u32,
    /// Camera image height, pixels.
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// A full simulator configuration (JSON, `SimConfig`); overrides --rope and --table.
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// Stop when the parent process dies (set by `collect --spawn-sim`, so that a collector
    /// killed with SIGKILL does not leave its robot node running).
    #[arg(long)]
    pub exit_with_parent: bool,
    /// Serve as a ROS 2 robot on rmw_zenoh (`--key-space rmw_zenoh`): ROS 2 topics and services,
    /// liveliness tokens, every message in ROS 2 CDR (docs/ros2.md).
    #[arg(long, conflicts_with = "key_space")]
    pub ros2: bool,
    #[command(flatten)]
    pub key_space: KeySpaceArgs,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        SimCommand::Serve(serve) => run_serve(serve),
    }
}

fn access_control(args: &ServeArgs) -> anyhow::Result<AccessControl> {
    if let Some(path) = &args.acl {
        return read_acl_file(path);
    }
    if args.allow_client.is_empty() {
        Ok(AccessControl::Open)
    } else {
        Ok(AccessControl::AllowClients(args.allow_client.clone()))
    }
}

fn sim_config(args: &ServeArgs) -> anyhow::Result<SimConfig> {
    let mut config = match &args.sim_config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{} is not a valid SimConfig JSON", path.display()))?
        }
        None => {
            let rope: RopePreset = args.rope.parse().map_err(|e| anyhow::anyhow!("--rope: {e}"))?;
            let table: TablePreset = args.table.parse().map_err(|e| anyhow::anyhow!("--table: {e}"))?;
            SimConfig::preset(rope, table)
        }
    };
    config.camera.width_px = args.width;
    config.camera.height_px = args.height;
    Ok(config)
}

pub fn run_serve(args: ServeArgs) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    if args.exit_with_parent {
        exit_with_parent()?;
    }
    let world = RopeWorld::new(sim_config(&args)?, args.seed).context("building the rope world")?;
    let node = NodeConfig {
        robot: args.robot.clone(),
        listen: args.listen.clone(),
        connect: Vec::new(),
        tls: args.tls.files()?,
        access: access_control(&args)?,
        frame_rate_hz: args.frame_rate_hz,
        state_rate_hz: args.state_rate_hz,
        rope: args.rope.clone(),
        table: args.table.clone(),
        seed: args.seed,
        key_space: key_space(&args)?,
    };
    let node = RobotNode::open(world, node).context("starting the robot node")?;
    eprintln!("robot {} listening on {}", args.robot, args.listen.join(", "));
    node.serve(stop)?;
    Ok(())
}

/// The key space served: `--ros2` is rmw_zenoh's in the given domain (0 by default).
fn key_space(args: &ServeArgs) -> anyhow::Result<KeySpace> {
    let mut flags = args.key_space.clone();
    if args.ros2 {
        flags.key_space = Some("rmw_zenoh".into());
    }
    flags.key_space(&RobotSection::default())
}

/// Asks the kernel to send SIGTERM (handled above: finish the action, then stop) when the parent
/// dies, and covers the race where it died before the request.
fn exit_with_parent() -> anyhow::Result<()> {
    let parent = std::os::unix::process::parent_id();
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number and touches no memory of ours.
    let rc = unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        anyhow::bail!(
            "cannot ask to exit with the parent process: {}",
            std::io::Error::last_os_error()
        );
    }
    if std::os::unix::process::parent_id() != parent || parent == 1 {
        anyhow::bail!("the parent process exited before the robot node started");
    }
    Ok(())
}
