//! `[ingest.ros2]`: how a rosbag2 recording maps onto episodes, transitions and frames.

use ropeline_vision::{RopeColour, TableColour};
use serde::{Deserialize, Serialize};

/// The topic map and the calibration of rosbag2 recordings. A recording is only read once
/// `rgb_topic`, `action_topic` and `table_to_image` are set: a bag does not say which of its
/// topics is the camera, which carries the actions, or where the table is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    /// The colour camera: `sensor_msgs/msg/Image` (`rgb8`, `bgr8`, `rgba8`, `bgra8`).
    pub rgb_topic: String,
    /// The depth image aligned to the colour camera (`16UC1` millimetres, 0 = no return, or
    /// `32FC1` metres); empty: frames carry no depth.
    pub depth_topic: String,
    /// The colour camera's `sensor_msgs/msg/CameraInfo`; its intrinsics are kept with each episode.
    /// Empty: none.
    pub camera_info_topic: String,
    /// The actions: `std_msgs/msg/String` holding one JSON object per phase (see [`JsonFields`]),
    /// or `geometry_msgs/msg/PoseArray` (two poses, pick and place in table metres, start an
    /// action at the message's stamp; an empty one marks it done).
    pub action_topic: String,
    /// The names the action messages' JSON uses.
    pub json: JsonFields,
    /// Row-major homography taking table metres `(x, y, 1)` to image pixels, from the lab's
    /// table-plane calibration; all zeros (the default) is unset.
    pub table_to_image: [[f64; 3]; 3],
    /// The after frame is the first stamped at least this long after the action is done (the rope
    /// comes to rest), seconds.
    pub settle_s: f64,
    /// A depth image belongs to the colour frame stamped within this many seconds of it.
    pub depth_tolerance_s: f64,
    /// The longest a colour frame takes from its `header.stamp` to the recorder (rosbag2's log
    /// time), seconds: ingest decompresses only the chunks logged within this of an action's start
    /// and of its settle time (and those holding actions), as the chunk index gives their times.
    pub frame_latency_s: f64,
    /// Decompress every chunk, as for a recording whose camera lags more than `frame_latency_s`;
    /// problems in frames no transition uses are then reported too.
    pub read_every_chunk: bool,
    /// Recorded as the episodes' robot.
    pub robot: String,
    /// Rope and table colours, for segmentation.
    pub rope: RopeColour,
    pub table: TableColour,
    /// The collection round the recording belongs to (0: random collection).
    pub round: u32,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            rgb_topic: String::new(),
            depth_topic: String::new(),
            camera_info_topic: String::new(),
            action_topic: String::new(),
            json: JsonFields::default(),
            table_to_image: [[0.0; 3]; 3],
            settle_s: 0.5,
            depth_tolerance_s: 0.01,
            frame_latency_s: 0.25,
            read_every_chunk: false,
            robot: "ros2".into(),
            rope: RopeColour::Red,
            table: TableColour::Green,
            round: 0,
        }
    }
}

impl Ros2Config {
    /// What is missing before a recording can be read, as the keys to set.
    pub fn unset_keys(&self) -> Vec<&'static str> {
        let mut missing = Vec::new();
        if self.rgb_topic.is_empty() {
            missing.push("rgb_topic");
        }
        if self.action_topic.is_empty() {
            missing.push("action_topic");
        }
        if self.table_to_image.iter().flatten().all(|v| *v == 0.0) {
            missing.push("table_to_image");
        }
        missing
    }

    pub fn settle_ns(&self) -> i64 {
        seconds_to_ns(self.settle_s)
    }

    pub fn frame_latency_ns(&self) -> i64 {
        seconds_to_ns(self.frame_latency_s)
    }

    pub fn depth_tolerance_ns(&self) -> i64 {
        seconds_to_ns(self.depth_tolerance_s)
    }
}

fn seconds_to_ns(s: f64) -> i64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).min(i64::MAX as f64) as i64
    } else {
        0
    }
}

/// The JSON form of an action message: one `std_msgs/msg/String` per phase, e.g.
/// `{"id": 7, "phase": "start", "pick": [312.5, 240.0], "place": [340.0, 198.0], "stamp_ns": 1700000000000000000}`
/// then `{"id": 7, "phase": "done", "stamp_ns": 1700000002500000000}`. The pick and the place (or
/// θ and length) come together, in the start or the done message; a `reset` phase ends the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JsonFields {
    /// The action's id (an integer); without it, actions are numbered in order.
    pub id: String,
    /// The phase field and its values.
    pub phase: String,
    pub start: String,
    pub done: String,
    pub reset: String,
    /// The pick pixel, `[x, y]` in the colour image (x right, y down).
    pub pick: String,
    /// The place pixel, `[x, y]`; or, instead, θ (radians, counter-clockwise from the table's +x
    /// axis) and the length (metres) of the drag on the table.
    pub place: String,
    pub theta: String,
    pub length: String,
    /// The robot time of the phase, integer nanoseconds on the camera's clock; a message without it
    /// is timed by its log (receive) time.
    pub stamp: String,
    /// `random`, `active` or `demo`; absent: `random`.
    pub source: String,
}

impl Default for JsonFields {
    fn default() -> Self {
        Self {
            id: "id".into(),
            phase: "phase".into(),
            start: "start".into(),
            done: "done".into(),
            reset: "reset".into(),
            pick: "pick".into(),
            place: "place".into(),
            theta: "theta".into(),
            length: "length".into(),
            stamp: "stamp_ns".into(),
            source: "source".into(),
        }
    }
}
