//! The collect job: record robot interactions into MCAP logs, from a robot on the bus or from the
//! simulator's robot node started for the job.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use ropeline_collect::{CollectConfig, CollectSummary, RandomPolicy, ZenohPolicy, collect, collect_with};

use crate::simnode::{self, SimNodeSpec};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyKind {
    /// The paper's self-supervised random policy.
    Random,
    /// Actions arriving on `ropeline/v1/<robot>/collector/actions`.
    Zenoh,
}

/// Where the robot is.
#[derive(Debug, Clone, PartialEq)]
pub enum RobotTarget {
    /// A robot already on the bus, at these Zenoh endpoints.
    Connect(Vec<String>),
    /// The simulator's node, started on a free loopback port for the job and stopped after.
    Spawn(SimNodeSpec),
}

/// One collection.
#[derive(Debug, Clone)]
pub struct CollectJob {
    /// The collector's settings; its `connect` is filled in from `robot`.
    pub config: CollectConfig,
    pub robot: RobotTarget,
    pub policy: PolicyKind,
    /// The random policy's seed.
    pub seed: u64,
}

/// Collects until the job's action count is done or SIGINT/SIGTERM stops it (the action under
/// way is finished and the log closed).
pub fn run(job: &CollectJob) -> Result<CollectSummary> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // The handlers outlive the collection (signal-hook cannot give the default back), so a
        // second signal, after the collection or during it, ends the process as the default would.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    let (_node, connect) = match &job.robot {
        RobotTarget::Connect(endpoints) => (None, endpoints.clone()),
        RobotTarget::Spawn(spec) => {
            let node = simnode::spawn(spec)?;
            let endpoint = node.endpoint.clone();
            (Some(node), vec![endpoint])
        }
    };
    let config = CollectConfig {
        connect,
        ..job.config.clone()
    };
    let summary = match job.policy {
        PolicyKind::Random => collect(config, &mut RandomPolicy::new(job.seed), &stop)?,
        PolicyKind::Zenoh => collect_with(
            config,
            |session, keys| {
                ZenohPolicy::subscribe(session, keys.collector_actions())
                    .map_err(|e| ropeline_collect::CollectError::Config(format!("subscribing to actions: {e}")))
            },
            &stop,
        )?,
    };
    Ok(summary)
}

/// The summary for a person, line by line.
pub fn lines(summary: &CollectSummary) -> Vec<String> {
    let mut out = vec![format!(
        "collected {} actions ({} failed, {} dropped), {} resets, {:.3} robot hours{}",
        summary.actions,
        summary.failed_actions,
        summary.dropped_actions,
        summary.resets,
        summary.robot_time_ns as f64 / 3.6e12,
        if summary.stopped { ", stopped by signal" } else { "" }
    )];
    out.extend(summary.files.iter().map(|f| format!("wrote {}", f.display())));
    out
}
