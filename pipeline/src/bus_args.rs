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
