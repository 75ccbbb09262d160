//! The robot node: serves a world (the rope simulator, or any [`World`]) on ropeline's Zenoh key
//! space (`ropeline_schemas::bus`), the same contract a bridge to a real robot implements, or on a
//! ROS 2 key space ([`NodeConfig::key_space`]: rmw_zenoh's, with the liveliness tokens that make it
//! a ROS 2 node, or zenoh-bridge-ros2dds's), carrying the same messages in ROS 2 CDR.
//!
//! It publishes camera frames (RGB and depth) at a rate of robot time plus one frame just before
//! and one just after every action, robot state at a higher rate, and events; it answers
//! `execute`, `reset`, `capture` and `info` queries one at a time, refusing bad requests with an
//! error reply that says what is wrong and serving on. Requests are checked as they arrive, before
//! they are queued, and the queue is bounded (`admission`), so a client sending malformed requests
//! or flooding the node costs it bounded memory and does not starve other clients. All publications use
//! `CongestionControl::Block`: a slow subscriber slows the robot down rather than losing data.
//!
//! It does not choose actions, record logs or segment images (that is the collector), and knows
//! nothing of the simulator's internals beyond `ropeline_sim`'s public API.

pub mod admission;
pub mod local;
pub mod node;
mod reply;
pub mod schedule;
pub mod scripted;
#[cfg(feature = "test-ca")]
pub mod test_ca;
pub mod world;

pub use admission::{MAX_REQUEST_BYTES, QUEUE_CAPACITY};
pub use local::{LocalNode, free_loopback_port};
pub use node::{NodeConfig, RobotError, RobotNode};
pub use scripted::ScriptedWorld;
pub use world::{ActionDone, ResetDone, SetStateError, World, WorldFailure, WorldFrame};
