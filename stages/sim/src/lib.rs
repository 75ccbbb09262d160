//! The rope world that stands in for the paper's Baxter robot: a rope of jointed capsules in
//! rapier3d lying on a table with one end clamped, a kinematic gripper performing the paper's
//! pick–lift–move–release primitive and its reset action, a simulated robot clock that advances as
//! the real robot would (~30 s an action), and a software top-down camera (RGB with shading and
//! shadows, depth, and a ground-truth rope mask).
//!
//! Same config, seed and actions give byte-identical frames: rapier runs single-threaded and the
//! only randomness (the initial rope shape) comes from the seed. Physics failures (NaN, explosions,
//! tunnelling, a rope coming apart) are detected after every action, reported as
//! [`SimError::Unstable`], and recovered from by resetting the rope straight.
//!
//! This crate does NOT talk to Zenoh or any other bus (the robot node wraps it), write logs in any
//! format (it only emits `tracing` events), or segment images: the rope mask it returns is ground
//! truth for testing the segmentation in `vision`, not a substitute for it.
//!
//! ```no_run
//! use ropeline_schemas::{Action, PixelPoint};
//! use ropeline_sim::{RopeWorld, SimConfig};
//!
//! let mut world = RopeWorld::new(SimConfig::default(), 7)?;
//! let before = world.render();
//! let action = Action::new(world.image_size(), PixelPoint::new(120.0, 120.0), 1.0, 0.05)?;
//! let outcome = world.execute(&action)?;
//! let after = world.render();
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod config;
mod error;
mod physics;
mod render;
mod shape;
mod state;
mod world;

pub use config::{
    CameraConfig, ClampConfig, PhysicsConfig, Rgb, RobotTiming, RopeConfig, RopePreset, SimConfig, TableConfig,
    TablePreset,
};
pub use error::SimError;
pub use render::{Capsule, RenderedFrame, Renderer};
pub use state::{ActionOutcome, GripperState, ResetOutcome, RopeState, SegmentPose};
pub use world::RopeWorld;
