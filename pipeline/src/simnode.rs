//! Starting the simulator's robot node (`ropeline sim serve`) as a child process on a free
//! loopback port, for the commands that drive a robot themselves when none is configured
//! (`collect --spawn-sim`, `eval`, `imitate`, `active-round`).

use std::net::{TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use ropeline_schemas::bus::KeySpace;

/// What the spawned node simulates.
#[derive(Debug, Clone, PartialEq)]
pub struct SimNodeSpec {
    pub robot: String,
    pub seed: u64,
    pub rope: String,
    pub table: String,
    pub width: u32,
    pub height: u32,
    pub frame_rate_hz: f64,
    /// A `SimConfig` JSON file.
    pub sim_config: Option<PathBuf>,
    /// The key space it serves (ropeline's, or a ROS 2 one).
    pub key_space: KeySpace,
}

impl SimNodeSpec {
    /// The default world (240×240, red rope on the green table) for `robot`.
    pub fn new(robot: &str, seed: u64) -> Self {
        Self {
            robot: robot.to_owned(),
            seed,
            rope: "red".into(),
            table: "green".into(),
            width: 240,
            height: 240,
            frame_rate_hz: 1.0,
            sim_config: None,
            key_space: KeySpace::Ropeline,
        }
    }
}

/// A running robot node; killed and reaped on drop.
pub struct SimNode {
    child: Child,
    /// Where it listens, e.g. `tcp/127.0.0.1:40123`.
    pub endpoint: String,
}

impl Drop for SimNode {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_loopback_port() -> Result<u16> {
    let listener = TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(listener.local_addr()?.port())
}

/// Starts `ropeline sim serve` (see [`ropeline_binary`]) and waits until it listens.
pub fn spawn(spec: &SimNodeSpec) -> Result<SimNode> {
    let port = free_loopback_port()?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut cmd = Command::new(ropeline_binary()?);
    cmd.args([
        "sim",
        "serve",
        "--exit-with-parent",
        "--listen",
        &endpoint,
        "--robot",
        &spec.robot,
    ])
    .args(["--seed", &spec.seed.to_string()])
    .args(["--rope", &spec.rope, "--table", &spec.table])
    .args(["--width", &spec.width.to_string(), "--height", &spec.height.to_string()])
    .args(["--frame-rate-hz", &spec.frame_rate_hz.to_string()]);
    if let Some(path) = &spec.sim_config {
        cmd.arg("--sim-config").arg(path);
    }
    cmd.args(["--key-space", spec.key_space.name()]);
    if let Some(domain) = spec.key_space.domain_id() {
        cmd.args(["--domain-id", &domain.to_string()]);
    }
    // Its own process group: a Ctrl-C to the parent must not kill the robot mid-action.
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let child = cmd
        .stdin(Stdio::null())
        .spawn()
        .context("starting `ropeline sim serve`")?;
    let mut node = SimNode { child, endpoint };
    wait_for_port(&mut node, port)?;
    Ok(node)
}

/// The `ropeline` binary that serves the simulator: `$ROPELINE_BIN` when set (a library caller,
/// such as a test, whose own executable is not `ropeline`), else this process's executable.
pub fn ropeline_binary() -> Result<PathBuf> {
    if let Some(path) = std::env::var_os("ROPELINE_BIN") {
        return Ok(PathBuf::from(path));
    }
    let exe = std::env::current_exe().context("locating the ropeline binary (set ROPELINE_BIN to it)")?;
    still_there(exe)
}

/// `exe`, unless it was replaced or removed since the process started: Linux then names it
/// `<path> (deleted)`, after a rebuild during a long job.
fn still_there(exe: PathBuf) -> Result<PathBuf> {
    if exe.to_string_lossy().ends_with(" (deleted)") || !exe.exists() {
        bail!(
            "this process's binary {} was replaced or removed while it ran (a rebuild during a long job?), so it \
             cannot start a simulator node from it; run the command again (finished work is kept), or set ROPELINE_BIN",
            exe.display()
        );
    }
    Ok(exe)
}

fn wait_for_port(node: &mut SimNode, port: u16) -> Result<()> {
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(60) {
        if let Some(status) = node.child.try_wait()? {
            bail!("`ropeline sim serve` exited early with {status}");
        }
        if TcpStream::connect(("127.0.0.1", port)).is_ok() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    bail!("`ropeline sim serve` did not listen on port {port} within 60 s")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replaced_or_removed_binary_is_refused_with_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let exe = dir.path().join("ropeline");
        std::fs::write(&exe, b"").unwrap();
        assert_eq!(still_there(exe.clone()).unwrap(), exe);
        for gone in [dir.path().join("ropeline (deleted)"), dir.path().join("missing")] {
            let err = still_there(gone).unwrap_err().to_string();
            assert!(
                err.contains("replaced or removed") && err.contains("run the command again"),
                "{err}"
            );
        }
    }
}
