//! rosbag2 recordings (`ros2 bag record -s mcap`): MCAP with header profile `ros2`, `cdr`
//! messages and `ros2msg` schemas, mapped onto episodes, transitions and frames through the topic
//! map and the table calibration of `[ingest.ros2]`.
//!
//! What it reads: colour `sensor_msgs/msg/Image` (`rgb8`, `bgr8`, `rgba8`, `bgra8`, padded rows)
//! or `sensor_msgs/msg/CompressedImage` (JPEG, PNG), depth (`16UC1` millimetres, `32FC1` metres), `sensor_msgs/msg/CameraInfo`, and actions as JSON
//! in `std_msgs/msg/String` with start, done and reset phases. Frames are chosen by
//! `header.stamp` (rosbag2 writes every MCAP `sequence` as 0, and log time is receive time).
//! A bag folder (`metadata.yaml` and its split files, see [`bagdir`]) is one recording: its files
//! are read in the order the metadata lists them through one cutter, so an episode, an action and
//! the frames around it run on across a split; each row keeps the hash and offsets of the file its
//! messages are in.
//! What it does not: `ros2idl` schemas (refused, named), message types other than those, or the
//! `rosbag2` metadata record (nothing in it is needed).

pub mod action;
pub mod bag;
pub mod bagdir;
pub mod cdr;
pub mod config;
mod cut;
pub mod image;
pub mod msgs;
pub mod plan;
mod rows;

pub use config::{JsonFields, Ros2Config};
pub use cut::Ros2Cutter;
pub use rows::Part;

/// The MCAP header profile rosbag2 writes.
pub const PROFILE: &str = "ros2";
