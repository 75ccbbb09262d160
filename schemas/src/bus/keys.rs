//! The keys of one robot: in ropeline's own key space, under `ropeline/v1/<robot>/`, or in a ROS 2
//! one ([`Ros2KeySpace`]).

use super::error::BusCodecError;
use super::ros2keys::{BusEntity, Ros2KeySpace};

/// Version of the key space and of every message on it.
pub const BUS_VERSION: u32 = 1;
/// First chunks of every key.
pub const KEY_PREFIX: &str = "ropeline/v1";
/// The robot name used when none is configured.
pub const DEFAULT_ROBOT: &str = "sim0";

/// Which key space a robot speaks: ropeline's own, or a ROS 2 one (see [`Ros2KeySpace`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum KeySpace {
    /// `ropeline/v1/<robot>/…`, JSON requests and results, [`FrameHeader`](super::FrameHeader)
    /// attachments.
    #[default]
    Ropeline,
    /// A ROS 2 robot's: ROS 2 topics and services, every message in ROS 2 CDR.
    Ros2(Ros2KeySpace),
}

impl KeySpace {
    /// The names configurations and flags use.
    pub const NAMES: [&'static str; 3] = ["ropeline", "rmw_zenoh", "ros2dds"];

    /// `ropeline`, `rmw_zenoh` (in ROS 2 domain `domain_id`) or `ros2dds`.
    pub fn from_name(name: &str, domain_id: u32) -> Result<Self, BusCodecError> {
        match name {
            "ropeline" => Ok(KeySpace::Ropeline),
            "rmw_zenoh" => Ok(KeySpace::Ros2(Ros2KeySpace::RmwZenoh { domain_id })),
            "ros2dds" => Ok(KeySpace::Ros2(Ros2KeySpace::Ros2Dds)),
            other => Err(BusCodecError::BadKeySpace(other.to_owned())),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            KeySpace::Ropeline => "ropeline",
            KeySpace::Ros2(Ros2KeySpace::RmwZenoh { .. }) => "rmw_zenoh",
            KeySpace::Ros2(Ros2KeySpace::Ros2Dds) => "ros2dds",
        }
    }

    /// The ROS 2 domain id, for rmw_zenoh's key space.
    pub fn domain_id(&self) -> Option<u32> {
        match self {
            KeySpace::Ros2(Ros2KeySpace::RmwZenoh { domain_id }) => Some(*domain_id),
            _ => None,
        }
    }
}

/// The keys of one robot in one key space.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    robot: String,
    space: KeySpace,
}

impl RobotKeys {
    /// The keys of `robot` in ropeline's key space.
    pub fn new(robot: &str) -> Result<Self, BusCodecError> {
        Self::in_space(robot, KeySpace::Ropeline)
    }

    /// The keys of `robot` in `space`. In a ROS 2 key space the name is the robot's ROS 2
    /// namespace, so it must also be a ROS 2 name token.
    pub fn in_space(robot: &str, space: KeySpace) -> Result<Self, BusCodecError> {
        let ok = !robot.is_empty() && robot.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !ok {
            return Err(BusCodecError::BadRobotName(robot.to_owned()));
        }
        let ros_ok = !robot.contains('-') && !robot.starts_with(|c: char| c.is_ascii_digit());
        if matches!(space, KeySpace::Ros2(_)) && !ros_ok {
            return Err(BusCodecError::BadRos2Name(robot.to_owned()));
        }
        Ok(Self {
            robot: robot.to_owned(),
            space,
        })
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    pub fn space(&self) -> KeySpace {
        self.space
    }

    fn key(&self, suffix: &str, entity: BusEntity) -> String {
        match &self.space {
            KeySpace::Ropeline => format!("{KEY_PREFIX}/{}/{suffix}", self.robot),
            KeySpace::Ros2(space) => space.key(&self.robot, entity),
        }
    }

    /// Every key of this robot (for one wildcard subscription).
    pub fn all(&self) -> String {
        match &self.space {
            KeySpace::Ropeline => format!("{KEY_PREFIX}/{}/**", self.robot),
            KeySpace::Ros2(space) => space.all(&self.robot),
        }
    }
    pub fn rgb(&self) -> String {
        self.key("camera/rgb", BusEntity::Rgb)
    }
    pub fn depth(&self) -> String {
        self.key("camera/depth", BusEntity::Depth)
    }
    /// The camera's intrinsics (`sensor_msgs/msg/CameraInfo`), published in ROS 2 key spaces only.
    pub fn camera_info(&self) -> Option<String> {
        matches!(self.space, KeySpace::Ros2(_)).then(|| self.key("", BusEntity::CameraInfo))
    }
    pub fn state(&self) -> String {
        self.key("state", BusEntity::State)
    }
    pub fn events(&self) -> String {
        self.key("events", BusEntity::Events)
    }
    pub fn info(&self) -> String {
        self.key("info", BusEntity::Info)
    }
    pub fn capture(&self) -> String {
        self.key("capture", BusEntity::Capture)
    }
    pub fn execute(&self) -> String {
        self.key("execute", BusEntity::Execute)
    }
    pub fn reset(&self) -> String {
        self.key("reset", BusEntity::Reset)
    }
    pub fn collector_actions(&self) -> String {
        self.key("collector/actions", BusEntity::CollectorActions)
    }
    /// The simulator's true rope state as JSON, for evaluation only (a real robot has none and
    /// does not declare it; the robot node answers `unavailable` where its world cannot say).
    pub fn true_state(&self) -> String {
        self.key("sim/true_state", BusEntity::TrueState)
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
        let ros = KeySpace::from_name("rmw_zenoh", 0).unwrap();
        assert_eq!(RobotKeys::new("sim-0").unwrap().robot(), "sim-0");
        for bad in ["sim-0", "0sim"] {
            assert_eq!(
                RobotKeys::in_space(bad, ros),
                Err(BusCodecError::BadRos2Name(bad.to_owned())),
                "a ROS 2 namespace has no '-' and does not start with a digit"
            );
        }
    }

    #[test]
    fn key_spaces_are_named_and_give_each_robot_its_keys() {
        for name in KeySpace::NAMES {
            assert_eq!(KeySpace::from_name(name, 3).unwrap().name(), name);
        }
        assert!(matches!(
            KeySpace::from_name("ros1", 0),
            Err(BusCodecError::BadKeySpace(_))
        ));
        let plain = RobotKeys::new("sim0").unwrap();
        assert_eq!(plain.rgb(), "ropeline/v1/sim0/camera/rgb");
        assert_eq!(plain.camera_info(), None);
        let rmw = RobotKeys::in_space("sim0", KeySpace::from_name("rmw_zenoh", 7).unwrap()).unwrap();
        assert!(
            rmw.rgb()
                .starts_with("7/sim0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_")
        );
        assert!(
            rmw.camera_info()
                .unwrap()
                .starts_with("7/sim0/camera/color/camera_info/sensor_msgs::msg::dds_::CameraInfo_/")
        );
        assert_eq!(rmw.all(), "7/sim0/**");
        let dds = RobotKeys::in_space("sim0", KeySpace::from_name("ros2dds", 0).unwrap()).unwrap();
        assert_eq!(dds.execute(), "sim0/execute");
        assert_eq!(dds.collector_actions(), "sim0/collector/actions");
    }
}
