//! The contracts every ropeline stage shares, each with a version number: the Arrow schemas of the
//! episode store's tables, the paper's action space and its discretisation, and the camera
//! calibration that converts between pixels in the camera image and metres on the table.
//!
//! This crate is the bottom of the dependency graph. It does no I/O and knows nothing of Parquet
//! files, MCAP logs, Zenoh sessions or models: it only says what their contents mean.

pub mod action;
pub mod bus;
pub mod calibration;
pub mod geometry;
pub mod link;
pub mod policy;
pub mod rows;
pub mod seeded;
pub mod tables;

pub use action::{
    Action, ActionError, ActionGrid, BinOffsets, DiscreteAction, LengthBin, PickClass, PickRegion, ThetaBin,
};
pub use calibration::{CalibrationError, CameraCalibration};
pub use geometry::{ImageSize, PixelPoint, TablePoint};
pub use tables::{Source, Split, Table};
