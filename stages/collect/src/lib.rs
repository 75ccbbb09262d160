//! The collector: drives a robot over Zenoh with a [`Policy`] and records everything it hears
//! into MCAP logs.
//!
//! The paper's self-supervised loop: segment the rope in the latest frame, let the policy choose a
//! pick-and-place ([`RandomPolicy`]: uniform on the rope, θ ~ U[0, 2π), l ~ U[1, 15] cm, or
//! [`ZenohPolicy`]: actions arriving over the bus), execute it, reset every 50 actions or when
//! too little rope is visible. [`Recorder`] writes chunked, compressed, indexed MCAP files that
//! rotate by size or robot time; [`logread`] reads them back, also after a crash.
//!
//! It talks to the robot only through `ropeline_schemas::bus` over Zenoh: it knows nothing of the
//! simulator, and it does not ingest logs into the episode store (that is `ingest`).

pub mod collector;
pub mod link;
pub mod logread;
pub mod policy;
pub mod recorder;

pub use collector::{CollectConfig, CollectError, CollectSummary, collect, collect_with};
pub use link::{LinkError, RobotLink};
pub use logread::{LogContents, LogReadError, LoggedMessage, read_log};
pub use policy::{Decision, Observation, Policy, RandomPolicy, ZenohPolicy};
pub use recorder::{Compression, RecordError, Recorder, RecorderConfig};
