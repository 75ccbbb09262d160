//! Rope perception from camera images, shared by the collector, ingest and evaluation.
//!
//! [`segment`]: the rope mask of an RGB (and optionally depth) image by colour, configured per rope
//! and table preset, and the paper's reset threshold on the rope's pixel count; [`points`]: an
//! evenly spread, fixed-size point set of a mask; [`thumbnail`]: the paper's 32×32 RGB thumbnail;
//! [`tps_rpm`]: TPS-RPM registration and the paper's rope distance.
//!
//! This crate does no I/O, knows nothing of Zenoh, MCAP or the store, and does not depend on the
//! simulator: it sees only pixels and points.

pub mod points;
pub mod segment;
pub mod thumbnail;
pub mod tps_rpm;

pub use points::{DEFAULT_POINT_COUNT, sample_points};
pub use segment::{
    ColourRule, Range, RopeColour, RopeMask, SegmentConfig, TableColour, VisionError, reset_threshold_pixels, segment,
    segment_with_depth,
};
pub use thumbnail::{area_weights, thumbnail};
