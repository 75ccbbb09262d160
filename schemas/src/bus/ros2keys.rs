//! The ROS 2 key spaces of the bus: rmw_zenoh's and zenoh-bridge-ros2dds's.
//!
//! A robot named `<robot>` is the ROS 2 node `/<robot>/ropeline_robot` (namespace `/<robot>`), and
//! each of its keys is a ROS 2 topic or service under that namespace ([`BusEntity`]):
//!
//! | entity | ROS 2 name | type |
//! | --- | --- | --- |
//! | RGB images | `/<robot>/camera/color/image_raw` | `sensor_msgs/msg/Image` (`rgb8`) |
//! | depth images | `/<robot>/camera/depth/image_raw` | `sensor_msgs/msg/Image` (`32FC1`, metres) |
//! | intrinsics | `/<robot>/camera/color/camera_info` | `sensor_msgs/msg/CameraInfo` |
//! | state | `/<robot>/robot/state` | `std_msgs/msg/String` (`ropeline.RobotState` JSON) |
//! | events | `/<robot>/robot/events` | `std_msgs/msg/String` (`ropeline.RobotEvent` JSON) |
//! | action proposals | `/<robot>/collector/actions` | `std_msgs/msg/String` (`ropeline.ActionProposal` JSON) |
//! | services | `/<robot>/{info,capture,execute,reset,sim/true_state}` | `ropeline_interfaces/srv/JsonCall` |
//!
//! - **rmw_zenoh** (ros2/rmw_zenoh `docs/design.md`): the key of a topic or service is
//!   `<domain_id>/<name without its leading slash>/<DDS type name>/<RIHS01 type hash>`, e.g.
//!   `0/sim0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/RIHS01_d31d…`; every entity is
//!   announced by a liveliness token under `@ros2_lv/<domain_id>/<session id>/<node id>/<entity
//!   id>/<kind>/<enclave>/<namespace>/<node>/<topic>/<type>/<hash>/<qos>` with `/` in names
//!   written `%` ([`Ros2KeySpace::liveliness_tokens`]). The collector's robot client is the node
//!   `/<robot>/ropeline_collector`, announcing its subscriptions and service clients the same way
//!   ([`Ros2KeySpace::client_liveliness_tokens`]), so `ros2 node list` shows it beside the robot.
//! - **zenoh-bridge-ros2dds**: the key is the ROS 2 name without its leading slash
//!   (`sim0/camera/color/image_raw`); the bridge announces types and QoS itself.

use sha2::{Digest, Sha256};

use super::ros2msg::GID_LEN;
use super::typehash::RosType;

/// The ROS 2 node name of a robot on the bus (its namespace is `/<robot>`).
pub const ROS2_NODE_NAME: &str = "ropeline_robot";
/// The ROS 2 node name of a robot's client, the collector (in the robot's namespace too).
pub const ROS2_CLIENT_NODE_NAME: &str = "ropeline_collector";
/// The prefix of rmw_zenoh's liveliness tokens.
pub const LIVELINESS_PREFIX: &str = "@ros2_lv";

/// Which ROS 2 key space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Ros2KeySpace {
    /// rmw_zenoh_cpp's keys in ROS 2 domain `domain_id` (`ROS_DOMAIN_ID`, 0 by default).
    RmwZenoh { domain_id: u32 },
    /// zenoh-bridge-ros2dds's keys: the ROS 2 name without its leading slash.
    Ros2Dds,
}

/// A topic or service of the robot, as a ROS 2 entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusEntity {
    Rgb,
    Depth,
    CameraInfo,
    State,
    Events,
    CollectorActions,
    Info,
    Capture,
    Execute,
    Reset,
    TrueState,
}

/// What a node does with an entity, and the entity kind rmw_zenoh's liveliness token names for it
/// (ros2/rmw_zenoh `docs/design.md`: `MP`, `MS`, `SS`, `SC`; a node itself is `NN`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EntityRole {
    Publisher,
    Subscription,
    ServiceServer,
    ServiceClient,
}

impl EntityRole {
    pub fn token_kind(self) -> &'static str {
        match self {
            EntityRole::Publisher => "MP",
            EntityRole::Subscription => "MS",
            EntityRole::ServiceServer => "SS",
            EntityRole::ServiceClient => "SC",
        }
    }
}

impl BusEntity {
    /// The services a robot client calls, in the order its entity ids are given after its
    /// subscriptions'.
    pub const CALLED: [BusEntity; 5] = [
        BusEntity::Info,
        BusEntity::Capture,
        BusEntity::Execute,
        BusEntity::Reset,
        BusEntity::TrueState,
    ];

    /// What the robot node publishes or serves, in the order its entity ids are given.
    pub const SERVED: [BusEntity; 10] = [
        BusEntity::Rgb,
        BusEntity::Depth,
        BusEntity::CameraInfo,
        BusEntity::State,
        BusEntity::Events,
        BusEntity::Info,
        BusEntity::Capture,
        BusEntity::Execute,
        BusEntity::Reset,
        BusEntity::TrueState,
    ];

    /// The name relative to the robot's namespace.
    pub fn relative_name(self) -> &'static str {
        match self {
            BusEntity::Rgb => "camera/color/image_raw",
            BusEntity::Depth => "camera/depth/image_raw",
            BusEntity::CameraInfo => "camera/color/camera_info",
            BusEntity::State => "robot/state",
            BusEntity::Events => "robot/events",
            BusEntity::CollectorActions => "collector/actions",
            BusEntity::Info => "info",
            BusEntity::Capture => "capture",
            BusEntity::Execute => "execute",
            BusEntity::Reset => "reset",
            BusEntity::TrueState => "sim/true_state",
        }
    }

    pub fn ros_type(self) -> RosType {
        match self {
            BusEntity::Rgb | BusEntity::Depth => RosType::Image,
            BusEntity::CameraInfo => RosType::CameraInfo,
            BusEntity::State | BusEntity::Events | BusEntity::CollectorActions => RosType::String,
            BusEntity::Info | BusEntity::Capture | BusEntity::Execute | BusEntity::Reset | BusEntity::TrueState => {
                RosType::JsonCall
            }
        }
    }

    pub fn is_service(self) -> bool {
        self.ros_type() == RosType::JsonCall
    }

    /// The fully qualified ROS 2 name, e.g. `/sim0/camera/color/image_raw`.
    pub fn ros_name(self, robot: &str) -> String {
        format!("/{robot}/{}", self.relative_name())
    }
}

/// `/` written as `%`, as rmw_zenoh writes names into liveliness tokens.
pub fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// rmw_zenoh's QoS chunk of a token (`qos_to_keyexpr`): each field left empty where it is
/// rmw_zenoh's default (reliable, volatile, keep last 42, infinite durations, automatic liveliness).
/// Publications are reliable and keep all (rmw_zenoh then blocks a publisher on congestion, as
/// ropeline's node does); services keep the last 10, as `rmw_qos_profile_services_default`.
fn qos_chunk(entity: BusEntity) -> &'static str {
    if entity.is_service() {
        "::,10:,:,:,,"
    } else {
        "::2,:,:,:,,"
    }
}

/// The GID of an entity: the first 16 bytes of the SHA-256 of its liveliness token. (rmw_zenoh
/// takes XXH3-128 of the token; ROS reads the GID from attachments and does not check it against
/// the token, so any stable 16 bytes serve.)
pub fn gid_of(token: &str) -> [u8; GID_LEN] {
    let digest = Sha256::digest(token.as_bytes());
    let mut gid = [0u8; GID_LEN];
    gid.copy_from_slice(&digest[..GID_LEN]);
    gid
}

impl Ros2KeySpace {
    /// The data key of `entity` of `robot`.
    pub fn key(&self, robot: &str, entity: BusEntity) -> String {
        let name = format!("{robot}/{}", entity.relative_name());
        match self {
            Ros2KeySpace::RmwZenoh { domain_id } => {
                let ty = entity.ros_type();
                format!("{domain_id}/{name}/{}/{}", ty.dds_name(), ty.hash())
            }
            Ros2KeySpace::Ros2Dds => name,
        }
    }

    /// Every data key of `robot`, for one wildcard subscription.
    pub fn all(&self, robot: &str) -> String {
        match self {
            Ros2KeySpace::RmwZenoh { domain_id } => format!("{domain_id}/{robot}/**"),
            Ros2KeySpace::Ros2Dds => format!("{robot}/**"),
        }
    }

    /// The liveliness tokens that make the robot node of session `zid` (the Zenoh session id as
    /// it prints) a ROS 2 node under rmw_zenoh: the node's, then one per entity it publishes or
    /// serves, with their entity ids. None for zenoh-bridge-ros2dds, which announces its own.
    pub fn liveliness_tokens(&self, robot: &str, zid: &str) -> Vec<(Option<BusEntity>, String)> {
        let served = BusEntity::SERVED.map(|e| {
            let role = if e.is_service() {
                EntityRole::ServiceServer
            } else {
                EntityRole::Publisher
            };
            (e, role)
        });
        self.node_tokens(robot, ROS2_NODE_NAME, zid, &served)
    }

    /// The liveliness tokens that make a robot client of session `zid` the ROS 2 node
    /// `/<robot>/ropeline_collector` under rmw_zenoh: the node's, a subscription's for each of
    /// `subscribed`, then a service client's for each service it calls ([`BusEntity::CALLED`]).
    /// None for zenoh-bridge-ros2dds.
    pub fn client_liveliness_tokens(
        &self,
        robot: &str,
        zid: &str,
        subscribed: &[BusEntity],
    ) -> Vec<(Option<BusEntity>, String)> {
        let entities: Vec<(BusEntity, EntityRole)> = subscribed
            .iter()
            .map(|&e| (e, EntityRole::Subscription))
            .chain(BusEntity::CALLED.map(|e| (e, EntityRole::ServiceClient)))
            .collect();
        self.node_tokens(robot, ROS2_CLIENT_NODE_NAME, zid, &entities)
    }

    /// The tokens of node `/<robot>/<node_name>` (node id 0 of its session) and of `entities`,
    /// whose entity ids are 1, 2, … in order.
    fn node_tokens(
        &self,
        robot: &str,
        node_name: &str,
        zid: &str,
        entities: &[(BusEntity, EntityRole)],
    ) -> Vec<(Option<BusEntity>, String)> {
        let Ros2KeySpace::RmwZenoh { domain_id } = self else {
            return Vec::new();
        };
        let node = format!("%/%{robot}/{node_name}");
        let mut tokens = vec![(None, format!("{LIVELINESS_PREFIX}/{domain_id}/{zid}/0/0/NN/{node}"))];
        for (i, &(entity, role)) in entities.iter().enumerate() {
            let kind = role.token_kind();
            let ty = entity.ros_type();
            tokens.push((
                Some(entity),
                format!(
                    "{LIVELINESS_PREFIX}/{domain_id}/{zid}/0/{}/{kind}/{node}/{}/{}/{}/{}",
                    i + 1,
                    mangle(&entity.ros_name(robot)),
                    ty.dds_name(),
                    ty.hash(),
                    qos_chunk(entity)
                ),
            ));
        }
        tokens
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IMAGE_HASH: &str = "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47";

    #[test]
    fn data_keys_follow_rmw_zenoh_and_the_bridge() {
        let rmw = Ros2KeySpace::RmwZenoh { domain_id: 0 };
        // The layout of ros2/rmw_zenoh docs/design.md: `0/chatter/std_msgs::msg::dds_::String_/RIHS01_…`.
        assert_eq!(
            rmw.key("sim0", BusEntity::Rgb),
            format!("0/sim0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/{IMAGE_HASH}")
        );
        assert_eq!(
            Ros2KeySpace::RmwZenoh { domain_id: 2 }.key("robot1", BusEntity::State),
            "2/robot1/robot/state/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        assert!(
            rmw.key("sim0", BusEntity::Execute)
                .starts_with("0/sim0/execute/ropeline_interfaces::srv::dds_::JsonCall_/RIHS01_")
        );
        assert_eq!(rmw.all("sim0"), "0/sim0/**");
        assert_eq!(
            Ros2KeySpace::Ros2Dds.key("sim0", BusEntity::Rgb),
            "sim0/camera/color/image_raw"
        );
        assert_eq!(
            Ros2KeySpace::Ros2Dds.key("sim0", BusEntity::TrueState),
            "sim0/sim/true_state"
        );
        assert_eq!(Ros2KeySpace::Ros2Dds.all("sim0"), "sim0/**");
    }

    #[test]
    fn liveliness_tokens_follow_rmw_zenoh() {
        let zid = "aac3178e146ba6f1fc6e6a4085e77f21";
        let tokens = Ros2KeySpace::RmwZenoh { domain_id: 2 }.liveliness_tokens("sim0", zid);
        // ros2/rmw_zenoh docs/design.md, "Graph Cache": a node is
        // `@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener` at the root namespace;
        // ours lives in `/sim0`.
        assert_eq!(
            tokens[0],
            (None, format!("@ros2_lv/2/{zid}/0/0/NN/%/%sim0/ropeline_robot"))
        );
        assert_eq!(
            tokens[1],
            (
                Some(BusEntity::Rgb),
                format!(
                    "@ros2_lv/2/{zid}/0/1/MP/%/%sim0/ropeline_robot/%sim0%camera%color%image_raw/sensor_msgs::msg::dds_::Image_/{IMAGE_HASH}/::2,:,:,:,,"
                )
            )
        );
        // A service server's token ends in the QoS chunk of the design's `add_two_ints` example.
        let (_, execute) = tokens.iter().find(|(e, _)| *e == Some(BusEntity::Execute)).unwrap();
        assert!(
            execute
                .contains("/SS/%/%sim0/ropeline_robot/%sim0%execute/ropeline_interfaces::srv::dds_::JsonCall_/RIHS01_")
        );
        assert!(execute.ends_with("/::,10:,:,:,,"), "{execute}");
        assert_eq!(tokens.len(), 1 + BusEntity::SERVED.len());
        // Every token splits into rmw_zenoh's 9 (node) or 13 (entity) non-empty chunks.
        for (entity, token) in &tokens {
            let chunks: Vec<&str> = token.split('/').collect();
            assert_eq!(chunks.len(), if entity.is_some() { 13 } else { 9 }, "{token}");
            assert!(chunks.iter().all(|c| !c.is_empty()), "{token}");
        }
        assert!(Ros2KeySpace::Ros2Dds.liveliness_tokens("sim0", zid).is_empty());
    }

    #[test]
    fn a_robot_client_announces_its_node_subscriptions_and_service_clients() {
        let zid = "5e1f0c3a2b7d48e9a0c1d2e3f4a5b6c7";
        let space = Ros2KeySpace::RmwZenoh { domain_id: 0 };
        let tokens = space.client_liveliness_tokens("sim0", zid, &[BusEntity::Rgb, BusEntity::State]);
        let keys: Vec<&str> = tokens.iter().map(|(_, t)| t.as_str()).collect();
        let string_hash = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
        let call = RosType::JsonCall.hash();
        // The layout of docs/design.md's `@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/
        // <namespace>/<node>/<name>/<type>/<hash>/<qos>`: a subscription is `MS`, a service client `SC`.
        assert_eq!(
            keys,
            [
                format!("@ros2_lv/0/{zid}/0/0/NN/%/%sim0/ropeline_collector"),
                format!(
                    "@ros2_lv/0/{zid}/0/1/MS/%/%sim0/ropeline_collector/%sim0%camera%color%image_raw/sensor_msgs::msg::dds_::Image_/{IMAGE_HASH}/::2,:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/2/MS/%/%sim0/ropeline_collector/%sim0%robot%state/std_msgs::msg::dds_::String_/{string_hash}/::2,:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/3/SC/%/%sim0/ropeline_collector/%sim0%info/ropeline_interfaces::srv::dds_::JsonCall_/{call}/::,10:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/4/SC/%/%sim0/ropeline_collector/%sim0%capture/ropeline_interfaces::srv::dds_::JsonCall_/{call}/::,10:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/5/SC/%/%sim0/ropeline_collector/%sim0%execute/ropeline_interfaces::srv::dds_::JsonCall_/{call}/::,10:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/6/SC/%/%sim0/ropeline_collector/%sim0%reset/ropeline_interfaces::srv::dds_::JsonCall_/{call}/::,10:,:,:,,"
                ),
                format!(
                    "@ros2_lv/0/{zid}/0/7/SC/%/%sim0/ropeline_collector/%sim0%sim%true_state/ropeline_interfaces::srv::dds_::JsonCall_/{call}/::,10:,:,:,,"
                ),
            ]
        );
        assert_eq!(tokens[1].0, Some(BusEntity::Rgb));
        // The robot's tokens are unchanged by the client's, and the two nodes differ.
        let robot = space.liveliness_tokens("sim0", zid);
        assert_eq!(robot[1].1.split('/').nth(5), Some("MP"));
        assert_ne!(robot[0].1, tokens[0].1);
        assert!(
            Ros2KeySpace::Ros2Dds
                .client_liveliness_tokens("sim0", zid, &[BusEntity::Rgb])
                .is_empty()
        );
    }

    #[test]
    fn gids_are_stable_and_distinct() {
        assert_eq!(gid_of("a"), gid_of("a"));
        assert_ne!(gid_of("a"), gid_of("b"));
    }
}
