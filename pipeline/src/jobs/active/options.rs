//! The options that decide what an active round computes; a resumed round must be given the same.

use ropeline_schemas::link::TlsFiles;
use serde::{Deserialize, Serialize};

use crate::config::TrainKnobs;

/// How the next model is trained from the parent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum TrainMode {
    /// Start from the parent's weights (all of them, streams not frozen).
    FineTune,
    /// Train from scratch on all the data up to this round.
    Retrain,
}

/// What the robot is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Target {
    /// The simulator's robot node, started on loopback for the round.
    Simulator {
        rope: String,
        table: String,
        width: u32,
        height: u32,
    },
    /// A robot already on the bus, behind TLS when `tls` is given.
    Robot {
        connect: Vec<String>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        tls: Option<TlsFiles>,
        /// The robot's key space (`ropeline`, `rmw_zenoh`, `ros2dds`); rounds recorded before it
        /// was an option read as ropeline's.
        #[serde(default = "ropeline_space", skip_serializing_if = "is_ropeline_space")]
        key_space: String,
        /// The ROS 2 domain of an rmw_zenoh robot.
        #[serde(default, skip_serializing_if = "is_zero")]
        domain_id: u32,
    },
}

fn ropeline_space() -> String {
    "ropeline".into()
}

fn is_ropeline_space(name: &str) -> bool {
    name == "ropeline"
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

/// Where the goals come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GoalsFrom {
    Simulator { count: usize, seed: u64 },
    Folder { path: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    pub mode: TrainMode,
    #[serde(flatten)]
    pub knobs: TrainKnobs,
    pub no_baseline: bool,
}

/// The options that decide what a round computes; a resumed round must be given the same.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundOptions {
    pub seed: u64,
    pub actions: u64,
    pub reset_every: u64,
    pub actions_per_goal: u32,
    pub robot: String,
    pub target: Target,
    pub goals: GoalsFrom,
    pub train: TrainOptions,
}

impl RoundOptions {
    /// The seed of round `k`'s collector and simulator.
    pub fn round_seed(&self, k: u32) -> u64 {
        self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(u64::from(k))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_robot_target_keeps_its_key_space_and_older_rounds_read_as_ropelines() {
        // A round recorded before the key space was an option.
        let old: Target = serde_json::from_str(r#"{"kind":"robot","connect":["tcp/127.0.0.1:7447"]}"#).unwrap();
        let Target::Robot {
            key_space, domain_id, ..
        } = &old
        else {
            panic!("{old:?}")
        };
        assert_eq!((key_space.as_str(), *domain_id), ("ropeline", 0));
        // ... and writes back exactly as it was, so a resumed round's options still match.
        assert_eq!(
            serde_json::to_string(&old).unwrap(),
            r#"{"kind":"robot","connect":["tcp/127.0.0.1:7447"]}"#
        );
        let ros = Target::Robot {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            tls: None,
            key_space: "rmw_zenoh".into(),
            domain_id: 3,
        };
        let json = serde_json::to_string(&ros).unwrap();
        assert!(json.contains(r#""key_space":"rmw_zenoh","domain_id":3"#), "{json}");
        assert_eq!(serde_json::from_str::<Target>(&json).unwrap(), ros);
    }
}
