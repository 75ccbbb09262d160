//! The MCAP topics of a ropeline log, their schemas, and the log's `ropeline` metadata record.

use serde::{Deserialize, Serialize};

use super::cdr::{IMAGE_MESSAGE_ENCODING, IMAGE_SCHEMA_ENCODING, IMAGE_SCHEMA_NAME, IMAGE_SCHEMA_TEXT};
use super::messages::{
    ActionRequest, ActionResult, CollectorEvent, JSON_MESSAGE_ENCODING, JSON_SCHEMA_ENCODING, JsonMessage,
    ResetRequest, ResetResult, RobotEvent, RobotState,
};
use crate::calibration::CameraCalibration;

/// MCAP topic of RGB camera frames ([`CameraImage`], ROS 2 `sensor_msgs/msg/Image`, CDR).
pub const TOPIC_RGB: &str = "/camera/rgb";
/// MCAP topic of depth camera frames ([`CameraImage`], `32FC1`).
pub const TOPIC_DEPTH: &str = "/camera/depth";
/// MCAP topic of [`RobotState`] messages.
pub const TOPIC_STATE: &str = "/robot/state";
/// MCAP topic of [`RobotEvent`] messages.
pub const TOPIC_EVENTS: &str = "/robot/events";
/// MCAP topic of the [`ActionRequest`]s the collector sent.
pub const TOPIC_ACTION_REQUEST: &str = "/collector/action_request";
/// MCAP topic of the [`ActionResult`]s the collector received.
pub const TOPIC_ACTION_RESULT: &str = "/collector/action_result";
/// MCAP topic of the [`ResetRequest`]s the collector sent.
pub const TOPIC_RESET_REQUEST: &str = "/collector/reset_request";
/// MCAP topic of the [`ResetResult`]s the collector received.
pub const TOPIC_RESET_RESULT: &str = "/collector/reset_result";
/// MCAP topic of the collector's own [`CollectorEvent`]s (robot silent, resumed, ...).
pub const TOPIC_COLLECTOR_EVENTS: &str = "/collector/events";
/// MCAP metadata record naming the robot, presets, seed, version and calibration.
pub const MCAP_METADATA_NAME: &str = "ropeline";
/// MCAP profile of ropeline logs (camera frames are ROS 2 messages).
pub const MCAP_PROFILE: &str = "ros2";

/// The topics of a ropeline MCAP log, each with its schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum McapTopic {
    Rgb,
    Depth,
    State,
    Events,
    ActionRequest,
    ActionResult,
    ResetRequest,
    ResetResult,
    CollectorEvents,
}

impl McapTopic {
    pub const ALL: [McapTopic; 9] = [
        McapTopic::Rgb,
        McapTopic::Depth,
        McapTopic::State,
        McapTopic::Events,
        McapTopic::ActionRequest,
        McapTopic::ActionResult,
        McapTopic::ResetRequest,
        McapTopic::ResetResult,
        McapTopic::CollectorEvents,
    ];

    pub fn name(self) -> &'static str {
        match self {
            McapTopic::Rgb => TOPIC_RGB,
            McapTopic::Depth => TOPIC_DEPTH,
            McapTopic::State => TOPIC_STATE,
            McapTopic::Events => TOPIC_EVENTS,
            McapTopic::ActionRequest => TOPIC_ACTION_REQUEST,
            McapTopic::ActionResult => TOPIC_ACTION_RESULT,
            McapTopic::ResetRequest => TOPIC_RESET_REQUEST,
            McapTopic::ResetResult => TOPIC_RESET_RESULT,
            McapTopic::CollectorEvents => TOPIC_COLLECTOR_EVENTS,
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// `(schema name, schema encoding, schema text, message encoding)`.
    pub fn schema(self) -> (&'static str, &'static str, &'static str, &'static str) {
        let json = |name, text| (name, JSON_SCHEMA_ENCODING, text, JSON_MESSAGE_ENCODING);
        match self {
            McapTopic::Rgb | McapTopic::Depth => (
                IMAGE_SCHEMA_NAME,
                IMAGE_SCHEMA_ENCODING,
                IMAGE_SCHEMA_TEXT,
                IMAGE_MESSAGE_ENCODING,
            ),
            McapTopic::State => json(RobotState::SCHEMA_NAME, RobotState::JSON_SCHEMA),
            McapTopic::Events => json(RobotEvent::SCHEMA_NAME, RobotEvent::JSON_SCHEMA),
            McapTopic::ActionRequest => json(ActionRequest::SCHEMA_NAME, ActionRequest::JSON_SCHEMA),
            McapTopic::ActionResult => json(ActionResult::SCHEMA_NAME, ActionResult::JSON_SCHEMA),
            McapTopic::ResetRequest => json(ResetRequest::SCHEMA_NAME, ResetRequest::JSON_SCHEMA),
            McapTopic::ResetResult => json(ResetResult::SCHEMA_NAME, ResetResult::JSON_SCHEMA),
            McapTopic::CollectorEvents => json(CollectorEvent::SCHEMA_NAME, CollectorEvent::JSON_SCHEMA),
        }
    }
}

/// The MCAP metadata record (`name` = [`MCAP_METADATA_NAME`]) of every log file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMetadata {
    pub robot: String,
    pub rope: String,
    pub table: String,
    pub robot_seed: u64,
    pub collector_seed: u64,
    pub software_version: String,
    pub bus_version: u32,
    pub calibration: CameraCalibration,
    /// The collection round: 0 for random collection, k for active round k. Written as the
    /// `round` key only when non-zero, so round-0 logs are unchanged (ingest reads absent as 0).
    #[serde(default)]
    pub round: u32,
}

impl LogMetadata {
    /// As MCAP metadata: string keys and values; the calibration is JSON.
    pub fn to_map(&self) -> std::collections::BTreeMap<String, String> {
        let calibration = serde_json::to_string(&self.calibration).unwrap_or_default();
        let round = (self.round != 0).then(|| ("round", self.round.to_string()));
        [
            ("robot", self.robot.clone()),
            ("rope", self.rope.clone()),
            ("table", self.table.clone()),
            ("robot_seed", self.robot_seed.to_string()),
            ("collector_seed", self.collector_seed.to_string()),
            ("software_version", self.software_version.clone()),
            ("bus_version", self.bus_version.to_string()),
            ("calibration", calibration),
        ]
        .into_iter()
        .chain(round)
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
    }
}
