//! The paper's evaluation (Sections V–VI): a demonstration (a sequence of rope images) is imitated
//! step by step on a robot by each of the four methods, measured the paper's way (TPS-RPM distance
//! to the demonstration after each step; knot-tying success) and shown as the paper's figures.
//!
//! - [`demonstrator`]: the scripted demonstrator that plays the human in the simulator ("L", "S",
//!   "W" from a straight rope, a one-step lookahead on the true state that shares no rule with any
//!   method, in [`demonstrator::shapes`]; the overhand knot tied with the robot's own actions, the
//!   knot task, in [`demonstrator::knot_planner`]; an extra knot arranged by hand through keyframe
//!   states, images and states but no actions, in [`demonstrator::hand_knot`]), and the seeded
//!   start perturbation of repeats. True states and actions are for evaluation only; seeds above
//!   [`demonstrator::TUNING_SEEDS`] are held out. [`folders`]: demonstration folders on disk (a
//!   demonstration's images and `demo.json`; a user's folder of images).
//! - [`ceilings`]: what a perfect model would score under the same rules: the demonstrator's
//!   planner closed loop (oracle), the demonstration's actions open loop (replay), and those
//!   actions through the model's classes and decoding (discretised replay).
//! - [`imitate`]: the loop. A [`RobotClient`](ropeline_collect::RobotClient) (the collector's
//!   client of the robot bus) talks to a robot node over Zenoh (reset, optionally to a true state;
//!   execute; the frame after; the simulator's true state; MCAP recording of everything it sends
//!   and sees); [`imitate()`] asks a [`Policy`](ropeline_schemas::policy::Policy) (or a
//!   ceiling) for each step's action toward the next demonstration image (or only the last one:
//!   [`GoalMode::FinalOnly`]), snaps the pick onto the rope ([`snap`]), executes and measures,
//!   in image pixels and, on the simulator, against the demonstration's true states in mm.
//! - [`evaluate`]: the protocol — runs planned over demonstrations × methods × repeats, spread
//!   over several robot nodes, summarised into [`results`] (mean/std per step, knot success with
//!   its 95 % interval, held-out demonstrations apart); [`journal`]: each finished run kept the
//!   moment it ends, so an interrupted evaluation, started again, runs only what is missing.
//! - [`knot`]: whether the true 3D rope state holds an overhand knot (projected crossings with
//!   over/under, closed above, Reidemeister I/II, the knot determinant).
//! - [`report`]: the figures (plotters, an embedded font), `report.json` and a self-contained HTML
//!   page; [`saved`]: the report's images kept on disk so it can be redrawn.
//!
//! This crate does NOT load models, indices or stores: the caller (the `ropeline eval` command)
//! builds the policies and hands them in as [`Method`](evaluate::Method)s, and starts the robot
//! nodes. It does not ingest demonstrations into the store, and the knot detector does not look at
//! images (it needs the true state, which only the simulator has) nor tell knots apart beyond what
//! the determinant can (see [`knot`]).
//!
//! ```
//! use ropeline_eval::knot::{Closure, analyse_polyline, has_overhand_knot};
//! use ropeline_sim::{RopeState, SegmentPose};
//!
//! let straight: Vec<SegmentPose> =
//!     (0..30).map(|i| SegmentPose { x: 0.025 * i as f64, y: 0.0, z: 0.0065, orientation: None }).collect();
//! let state = RopeState { segments: straight, radius_m: 0.0065, segment_length_m: 0.025 };
//! assert!(!has_overhand_knot(&state));
//! assert_eq!(analyse_polyline(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], Closure::Clamp).crossings, 0);
//! ```

pub mod ceilings;
pub mod demonstrator;
pub mod evaluate;
pub mod folders;
pub mod imitate;
pub mod journal;
pub mod knot;
pub mod knot_trials;
pub mod report;
pub mod results;
pub mod saved;
pub mod snap;

pub use ceilings::{CEILINGS, Discretised, DiscretisedOracle, DiscretisedReplay, Oracle, Replay};
pub use demonstrator::knot_planner::{
    KnotAttempt, KnotPlanConfig, KnotPlanError, knot_progress, replay_actions, tie_overhand_knot,
};
pub use demonstrator::{
    CandidateGrid, DemoConfig, DemoError, Demonstration, Shape, demonstrate, demonstrate_overhand_knot,
};
pub use folders::{load_image_folder, save_demo_folder};
pub use imitate::{
    Actor, Ceiling, GoalMode, ImitateConfig, ImitateError, ImitationRun, ReplayPolicy, StepView, imitate,
};
pub use knot::{KnotReport, KnotVerdict, analyse, analyse_polyline, has_overhand_knot, verdict};
pub use snap::{Snapped, snap_pick};
