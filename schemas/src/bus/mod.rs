//! The robot bus: ropeline's Zenoh key space, the messages on it, and the MCAP topics they are
//! logged under.
//!
//! This is the contract between a robot (the simulator's robot node, or a bridge to a real robot)
//! and its clients (the collector, the active-round job). Everything here is plain data and byte
//! codecs; opening Zenoh sessions and writing MCAP files is the business of the stages.
//!
//! # Key space (version [`BUS_VERSION`])
//!
//! Every key starts with `ropeline/v1/<robot>/`, where `<robot>` is the robot's name (one Zenoh
//! chunk: no `/`, `*`, `$`, `?`, `#`). A bridge for a real robot publishes and answers the same keys.
//!
//! | key | kind | payload |
//! | --- | --- | --- |
//! | `camera/rgb` | publication | [`CameraImage`] `rgb8` as ROS 2 `sensor_msgs/msg/Image`, CDR |
//! | `camera/depth` | publication | [`CameraImage`] `32FC1` (metres from the camera) as above |
//! | `state` | publication | [`RobotState`], JSON |
//! | `events` | publication | [`RobotEvent`], JSON |
//! | `info` | queryable | no payload → [`RobotInfo`], JSON |
//! | `capture` | queryable | no payload → publishes one frame now, replies [`CaptureResult`], JSON |
//! | `execute` | queryable | [`ActionRequest`] → [`ActionResult`], or an error reply [`BusError`], JSON |
//! | `reset` | queryable | [`ResetRequest`] (simulator only: with a `rope_state` to place) → [`ResetResult`], or an error reply [`BusError`], JSON |
//! | `collector/actions` | publication | [`ActionProposal`], JSON: actions for the collector to run |
//!
//! Every camera sample carries a [`FrameHeader`] as its Zenoh attachment (16 bytes): the frame's
//! sequence number (its *frame id*, the same for the RGB and depth image of one frame) and its robot
//! time. The RGB and depth images of a frame are published back to back, RGB first.
//!
//! # Time
//!
//! All times are *robot time*: nanoseconds on the robot's own clock (`i64`, never negative; Unix
//! time on a real robot, the simulator starts at 2016-09-01 UTC). The simulator advances it as a
//! Baxter would (arm motion, settling), so one action takes about 30 s of robot time however fast
//! the simulation runs. Periodic frames and states fall on multiples of their period.
//!
//! # Deploying beyond loopback
//!
//! Tests and the default configuration only use `tcp/127.0.0.1:PORT` with multicast scouting and
//! gossip off. A real deployment listens on `tls/HOST:PORT` with certificates and access control
//! ([`crate::link`]: `--tls-ca`, `--tls-cert`, `--tls-key`, `--allow-client`, `--acl`).
//!
//! # Modules
//!
//! [`keys`] names the keys, [`cdr`] encodes camera frames (ROS 2 CDR) and their attachment,
//! [`messages`] holds the JSON requests, results and events, [`topics`] the MCAP topics and the
//! log's metadata record; [`error`] is the one error type they share. A robot may also speak a
//! ROS 2 key space ([`KeySpace::Ros2`]): [`ros2keys`] names its topics, services and liveliness
//! tokens, [`typehash`] gives their types' RIHS01 hashes, [`ros2msg`] their CDR messages and
//! [`wire`] says how each key space carries the same JSON messages. Everything is re-exported
//! here, so `schemas::bus::X` names any of it.
//!
//! # ROS 2 key spaces
//!
//! With [`KeySpace::Ros2`] the robot `<robot>` is the ROS 2 node `/<robot>/ropeline_robot`: its
//! camera on `/<robot>/camera/color/image_raw` (`sensor_msgs/msg/Image`), depth and
//! `camera_info` beside it, state and events as `std_msgs/msg/String` holding the JSON above,
//! and the queryables as ROS 2 services of type `ropeline_interfaces/srv/JsonCall`, in rmw_zenoh's
//! key layout (`<domain_id>/<name>/<type>/<RIHS01 hash>`, liveliness tokens under `@ros2_lv`)
//! or zenoh-bridge-ros2dds's (the name alone). See [`ros2keys`] for the table.

pub mod cdr;
pub mod error;
pub mod keys;
pub mod messages;
pub mod ros2keys;
pub mod ros2msg;
pub mod topics;
pub mod typehash;
pub mod wire;

pub use cdr::*;
pub use error::*;
pub use keys::*;
pub use messages::*;
pub use ros2keys::*;
pub use ros2msg::*;
pub use topics::*;
pub use typehash::{RIHS01_PREFIX, RosType};
pub use wire::*;
