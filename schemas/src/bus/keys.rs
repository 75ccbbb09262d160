//! ropeline's Zenoh key space: the keys of one robot under `ropeline/v1/<robot>/`.

use super::error::BusCodecError;

/// Version of the key space and of every message on it.
pub const BUS_VERSION: u32 = 1;
/// First chunks of every key.
pub const KEY_PREFIX: &str = "ropeline/v1";
/// The robot name used when none is configured.
pub const DEFAULT_ROBOT: &str = "sim0";

/// The keys of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    robot: String,
}

impl RobotKeys {
    pub fn new(robot: &str) -> Result<Self, BusCodecError> {
        let ok = !robot.is_empty() && robot.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self {
                robot: robot.to_owned(),
            })
        } else {
            Err(BusCodecError::BadRobotName(robot.to_owned()))
        }
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    fn key(&self, suffix: &str) -> String {
        format!("{KEY_PREFIX}/{}/{suffix}", self.robot)
    }

    /// Every key of this robot (for one wildcard subscription).
    pub fn all(&self) -> String {
        self.key("**")
    }
    pub fn rgb(&self) -> String {
        self.key("camera/rgb")
    }
    pub fn depth(&self) -> String {
        self.key("camera/depth")
    }
    pub fn state(&self) -> String {
        self.key("state")
    }
    pub fn events(&self) -> String {
        self.key("events")
    }
    pub fn info(&self) -> String {
        self.key("info")
    }
    pub fn capture(&self) -> String {
        self.key("capture")
    }
    pub fn execute(&self) -> String {
        self.key("execute")
    }
    pub fn reset(&self) -> String {
        self.key("reset")
    }
    pub fn collector_actions(&self) -> String {
        self.key("collector/actions")
    }
    /// The simulator's true rope state as JSON, for evaluation only (a real robot has none and
    /// does not declare it; the robot node answers `unavailable` where its world cannot say).
    pub fn true_state(&self) -> String {
        self.key("sim/true_state")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_names_are_single_key_chunks() {
        assert_eq!(RobotKeys::new("sim0").unwrap().execute(), "ropeline/v1/sim0/execute");
        for bad in ["", "a/b", "a*", "x y", "$x"] {
            assert!(RobotKeys::new(bad).is_err(), "{bad}");
        }
    }
}
