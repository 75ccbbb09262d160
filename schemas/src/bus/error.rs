//! The one error type of the bus's codecs and key names.

use crate::action::ActionError;

/// Bad input on the bus. Every message says what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BusCodecError {
    #[error("robot name {0:?} is not a single key chunk: use letters, digits, '-' and '_'")]
    BadRobotName(String),
    #[error(
        "robot name {0:?} is the robot's ROS 2 namespace in a ROS 2 key space: use letters, digits and '_', not starting with a digit"
    )]
    BadRos2Name(String),
    #[error("CDR image message is truncated: needed {needed} bytes at offset {offset}, message has {len}")]
    Truncated { offset: usize, needed: usize, len: usize },
    #[error("CDR image message has unsupported encapsulation {0:02x?}; expected little-endian CDR 00 01")]
    BadEncapsulation([u8; 2]),
    #[error("CDR string at offset {0} is not NUL-terminated UTF-8")]
    BadString(usize),
    #[error("image encoding {0:?} is not supported; use \"rgb8\" or \"32FC1\"")]
    BadPixelEncoding(String),
    #[error("image is big-endian; ropeline only reads little-endian images")]
    BigEndian,
    #[error("image {width}x{height} {encoding}: step {step} and {data_len} data bytes do not match")]
    BadLayout {
        width: u32,
        height: u32,
        encoding: String,
        step: u32,
        data_len: usize,
    },
    #[error("image stamp {sec} s {nanosec} ns is not a valid robot time")]
    BadStamp { sec: i32, nanosec: u32 },
    #[error("frame header must be 16 bytes, got {0}")]
    BadFrameHeader(usize),
    #[error("rmw_zenoh attachment must be 33 bytes (sequence number, timestamp, GID length 16, GID), got {0}")]
    BadRos2Attachment(usize),
    #[error("key space {0:?} is not known; use \"ropeline\", \"rmw_zenoh\" or \"ros2dds\"")]
    BadKeySpace(String),
    #[error("malformed {what} JSON: {message}")]
    Json { what: &'static str, message: String },
    #[error("invalid action request {action_id}: {source}")]
    InvalidAction { action_id: u64, source: ActionError },
}
