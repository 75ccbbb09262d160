//! The paper's evaluation (issue 7): imitating a human's demonstration step by step with each of the
//! four methods, the paper's metrics (TPS-RPM distance per step, knot-tying success) and its report.
//!
//! Today this crate holds only the first piece of that: [`knot`], a knot detector that reads the
//! simulator's true 3D rope state and decides whether an overhand knot (a trefoil) is tied in it,
//! for the paper's knot-tying success rate (Fig. 6). It works on the rope's geometry alone: the
//! crossings of its projection onto the table with their over/under and signs, closed "at infinity
//! above", reduced with Reidemeister I and II moves, and decided with an exact knot invariant (the
//! knot determinant).
//!
//! Beside it: [`snap`], the paper's rule that a pick missing the rope moves to the nearest rope
//! pixel, and [`demo`], a scripted demonstrator that plays the human in the simulator (the shapes
//! "L", "S" and "W" from a straight rope, as images, with the true states and actions kept for
//! evaluation only), and reading a user's folder of demonstration images.
//!
//! And [`imitate`]: the imitation loop's core. A [`RobotClient`] talks to a robot node over Zenoh;
//! [`imitate()`] resets it (in the simulator, to the demonstration's first true state), then for each
//! step asks a [`Policy`](ropeline_schemas::policy::Policy) for the action from the current image
//! toward the demonstration's next one, snaps its pick, executes it and records the TPS-RPM rope
//! distance to the demonstration; [`ReplayPolicy`] replays recorded actions (a test stub).
//!
//! This crate does NOT yet have the `ropeline imitate` command, record runs (MCAP, the store's
//! evaluation runs), run the paper's four methods or repeats, ingest demonstrations into the store
//! (MCAP or source `demo`), script a knot demonstration, or write the report; and the knot detector does not look at
//! images (it needs the true state, which only the simulator has) nor tell knots apart beyond what
//! the determinant can (see [`knot`]).
//!
//! ```
//! use ropeline_eval::knot::{analyse_polyline, has_overhand_knot};
//! use ropeline_sim::{RopeState, SegmentPose};
//!
//! let straight: Vec<SegmentPose> =
//!     (0..30).map(|i| SegmentPose { x: 0.025 * i as f64, y: 0.0, z: 0.0065, orientation: None }).collect();
//! let state = RopeState { segments: straight, radius_m: 0.0065, segment_length_m: 0.025 };
//! assert!(!has_overhand_knot(&state));
//! assert_eq!(analyse_polyline(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]).crossings, 0);
//! ```

pub mod demo;
pub mod imitate;
pub mod knot;
pub mod snap;

pub use demo::{DemoConfig, DemoError, Demonstration, Shape, demonstrate, load_image_folder, save_demo_folder};
pub use imitate::{ImitateConfig, ImitateError, ImitationRun, ReplayPolicy, RobotClient, imitate};
pub use knot::{KnotReport, analyse, analyse_polyline, has_overhand_knot};
pub use snap::{Snapped, snap_pick};
