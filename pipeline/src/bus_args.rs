//! The key-space flags that every command driving or serving a robot shares: which key space the
//! robot speaks (ropeline's, or a ROS 2 robot's on rmw_zenoh or behind zenoh-bridge-ros2dds) and,
//! for rmw_zenoh, its ROS 2 domain.

use anyhow::{Result, anyhow};
use ropeline_schemas::bus::KeySpace;

use crate::config::RobotSection;

#[derive(Debug, Clone, Default, clap::Args)]
pub struct KeySpaceArgs {
    /// The robot's key space: ropeline, rmw_zenoh (a ROS 2 robot on rmw_zenoh) or ros2dds (one
    /// behind zenoh-bridge-ros2dds). Default: `[robot] key_space`.
    #[arg(long)]
    pub key_space: Option<String>,
    /// The ROS 2 domain id of an rmw_zenoh robot (ROS_DOMAIN_ID). Default: `[robot] domain_id`.
    #[arg(long)]
    pub domain_id: Option<u32>,
}

impl KeySpaceArgs {
    /// The key space the flags, else `section`, name.
    pub fn key_space(&self, section: &RobotSection) -> Result<KeySpace> {
        let name = self.key_space.as_deref().unwrap_or(&section.key_space);
        let domain = self.domain_id.unwrap_or(section.domain_id);
        KeySpace::from_name(name, domain).map_err(|e| anyhow!("--key-space / [robot] key_space: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use ropeline_schemas::bus::Ros2KeySpace;

    use super::*;

    #[test]
    fn flags_override_the_robot_section_and_bad_names_say_which_exist() {
        let section = RobotSection {
            key_space: "rmw_zenoh".into(),
            domain_id: 7,
        };
        let none = KeySpaceArgs::default();
        assert_eq!(
            none.key_space(&section).unwrap(),
            KeySpace::Ros2(Ros2KeySpace::RmwZenoh { domain_id: 7 })
        );
        assert_eq!(none.key_space(&RobotSection::default()).unwrap(), KeySpace::Ropeline);
        let domain = KeySpaceArgs {
            key_space: None,
            domain_id: Some(2),
        };
        assert_eq!(
            domain.key_space(&section).unwrap(),
            KeySpace::Ros2(Ros2KeySpace::RmwZenoh { domain_id: 2 })
        );
        let bridge = KeySpaceArgs {
            key_space: Some("ros2dds".into()),
            domain_id: None,
        };
        assert_eq!(
            bridge.key_space(&section).unwrap(),
            KeySpace::Ros2(Ros2KeySpace::Ros2Dds)
        );
        let bad = KeySpaceArgs {
            key_space: Some("dds".into()),
            domain_id: None,
        };
        let err = bad.key_space(&section).unwrap_err().to_string();
        assert!(
            err.contains("\"dds\"") && err.contains("rmw_zenoh") && err.contains("ros2dds"),
            "{err}"
        );
    }
}
