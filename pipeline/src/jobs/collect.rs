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
    /// Actions arriving on the robot's `collector/actions` key (`ropeline/v1/<robot>/collector/actions`,
    /// or `/<robot>/collector/actions` as `std_msgs/msg/String` in a ROS 2 key space).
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
    let stop = stop_on_signals()?;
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
                ZenohPolicy::subscribe_keys(session, keys)
                    .map_err(|e| ropeline_collect::CollectError::Config(format!("subscribing to actions: {e}")))
            },
            &stop,
        )?,
    };
    Ok(summary)
}

/// Collects with `robots` simulated robots side by side (one process each, so they scale with
/// cores): robot `i` has world and policy seed `seed + i`, writes its own logs
/// (`<robot>-s<seed + i>-*.mcap`), and does its share of the job's actions (the first robots one
/// more where they do not divide evenly). One robot is exactly [`run`]. A robot's error is
/// reported after the others have finished, so no log is left open.
pub fn run_robots(job: &CollectJob, robots: usize) -> Result<CollectSummary> {
    if robots <= 1 {
        return run(job);
    }
    let RobotTarget::Spawn(spec) = &job.robot else {
        anyhow::bail!("--robots {robots} needs --spawn-sim: side-by-side robots are simulated ones");
    };
    if job.policy != PolicyKind::Random {
        // Every robot would take the same actions from the one topic.
        anyhow::bail!("--robots {robots} works with --policy random only");
    }
    let jobs: Vec<CollectJob> = (0..robots as u64)
        .map(|i| robot_job(job, spec, i, robots as u64))
        .filter(|j| j.config.actions > 0)
        .collect();
    let results: Vec<Result<CollectSummary>> = std::thread::scope(|scope| {
        let handles: Vec<_> = jobs.iter().map(|j| scope.spawn(move || run(j))).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a collection thread panicked")))
            })
            .collect()
    });
    let mut total = CollectSummary::default();
    for (j, r) in jobs.iter().zip(results) {
        let s = r.with_context(|| format!("robot with seed {}", j.seed))?;
        total.actions += s.actions;
        total.resets += s.resets;
        total.failed_actions += s.failed_actions;
        total.dropped_actions += s.dropped_actions;
        total.robot_time_ns += s.robot_time_ns;
        total.files.extend(s.files);
        total.stopped |= s.stopped;
    }
    Ok(total)
}

/// Robot `i` of `n`: its seeds, its log names and its share of the actions.
fn robot_job(job: &CollectJob, spec: &SimNodeSpec, i: u64, n: u64) -> CollectJob {
    let actions = job.config.actions / n + u64::from(i < job.config.actions % n);
    let seed = job.seed + i;
    let mut config = job.config.clone();
    config.actions = actions;
    config.seed = job.config.seed + i;
    config.recorder.prefix = format!("{}-s{seed}", config.robot);
    CollectJob {
        config,
        robot: RobotTarget::Spawn(SimNodeSpec {
            seed: spec.seed + i,
            ..spec.clone()
        }),
        policy: job.policy,
        seed,
    }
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

/// A flag SIGINT and SIGTERM set, for a collection to stop at the end of its action. The handlers
/// outlive the collection (signal-hook cannot give the default back), so a second signal, during
/// the collection or after it (a round's training, a run's later stages), ends the process as the
/// default would.
pub(crate) fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Registered first, so it sees the flag as the earlier signals left it.
        signal_hook::flag::register_conditional_shutdown(signal, 128 + signal, Arc::clone(&stop))
            .context("installing signal handlers")?;
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    Ok(stop)
}
