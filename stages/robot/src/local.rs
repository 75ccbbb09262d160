//! A robot node served from a thread of this process on a free loopback port: for tests, and for
//! programs that embed a world rather than start `ropeline sim serve`. Dropping it stops the node
//! and waits for its thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crate::node::{NodeConfig, RobotError, RobotNode};
use crate::world::World;

/// A free TCP port on 127.0.0.1 (free when asked; the node binds it right after).
pub fn free_loopback_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// A node serving in a background thread.
pub struct LocalNode {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Result<(), RobotError>>>,
    /// Where it listens, `tcp/127.0.0.1:<port>` (`tls/…` when the config has certificates).
    pub endpoint: String,
}

impl LocalNode {
    /// Serves `world` with `config`, listening only on a free loopback port (`config.listen` and
    /// `config.connect` are replaced).
    pub fn serve<W: World + 'static>(world: W, mut config: NodeConfig) -> Result<Self, RobotError> {
        let port = free_loopback_port().map_err(|e| RobotError::Zenoh(format!("finding a free loopback port: {e}")))?;
        let scheme = if config.tls.is_some() { "tls" } else { "tcp" };
        let endpoint = format!("{scheme}/127.0.0.1:{port}");
        config.listen = vec![endpoint.clone()];
        config.connect = Vec::new();
        let node = RobotNode::open(world, config)?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::spawn(move || node.serve(flag));
        Ok(Self {
            stop,
            thread: Some(thread),
            endpoint,
        })
    }

    /// Stops the node and returns how its serving ended.
    pub fn stop(mut self) -> Result<(), RobotError> {
        self.finish()
    }

    fn finish(&mut self) -> Result<(), RobotError> {
        self.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(RobotError::Panicked),
            None => Ok(()),
        }
    }
}

impl Drop for LocalNode {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::warn!("local robot node ended with an error: {e}");
        }
    }
}
