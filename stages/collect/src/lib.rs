//! The collector: drives a robot over Zenoh with a [`Controller`] and records everything it hears
//! into MCAP logs.
//!
//! The paper's self-supervised loop: segment the rope in the latest frame, let the controller choose a
//! pick-and-place ([`RandomPolicy`]: uniform on the rope, θ ~ U[0, 2π), l ~ U[1, 15] cm, or
//! [`ZenohPolicy`]: actions arriving over the bus), execute it, reset every 50 actions or when
//! too little rope is visible. [`Recorder`] writes chunked, compressed, indexed MCAP files that
//! rotate by size or robot time; [`logread`] reads them back, also after a crash.
//!
//! [`RobotClient`] is the workspace's one client of the robot bus (`ropeline_schemas::bus`): the
//! collector streams through it, and the imitation loop, the evaluation and active rounds ask it
//! request by request (reset, optionally to a true state; execute; capture; info), recording the
//! run into the same MCAP logs.
//!
//! It talks to the robot only through `ropeline_schemas::bus` over Zenoh: it knows nothing of the
//! simulator, and it does not ingest logs into the episode store (that is `ingest`).

pub mod client;
pub mod collector;
pub mod logread;
pub mod policy;
pub mod recorder;

pub use client::{BusSample, ClientError, DEFAULT_TIMEOUT, Pending, RobotClient, open_session, segment_config_for};
pub use collector::{CollectConfig, CollectError, CollectSummary, collect, collect_with};
pub use logread::{LogContents, LogReadError, LoggedMessage, decode_topic, read_log};
pub use policy::{Controller, Decision, FrameView, RandomPolicy, ZenohPolicy};
pub use recorder::{Compression, RecordError, Recorder, RecorderConfig};
