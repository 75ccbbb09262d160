//! Exact k-nearest-neighbour search over the store's transitions, for the paper's nearest-neighbour
//! baseline, and the two baseline policies (Section VI of the paper).
//!
//! Each transition is the pair (thumbnail of its before frame, thumbnail of its after frame), 32×32
//! RGB `u8`. A query is (current thumbnail, goal thumbnail). The pair distance is the sum of the two
//! images' Euclidean distances in raw RGB at 32×32:
//! `d = ‖before − current‖₂ + ‖after − goal‖₂`, each over the 3072 bytes as integers (see
//! [`kernel`]). The search is exact and parallel with `rayon`: one query streams the data once; a
//! batch computes the distances as an integer matrix product over tiles of the index (see `gemm`),
//! equal to the scan's exactly.
//!
//! An index is built from one pinned store snapshot and saved beside the store under
//! `_indexes/knn-<snapshot>.bin` with that snapshot's id; loading it for another snapshot is refused
//! until it is rebuilt (an incremental build appends only the transitions it lacks).
//!
//! This crate does NOT build an approximate index: at the store's size (~60K pairs, ~370 MB of
//! thumbnails) one exact query takes ~17–25 ms on 2 cores (`cargo bench -p ropeline-index`:
//! ~60 queries/s alone, ~230/s in batches of 256 against ~80/s for the scan in the same run), and
//! recall@1 = 1 by construction; no approximate index was tried or measured. It does not decode
//! PNGs or talk to the robot.

pub mod baselines;
pub mod build;
mod gemm;
pub mod kernel;
pub mod knn;
mod neighbour;

pub use baselines::{NearestNeighbourPolicy, TpsRpmPlan, TpsRpmPolicy};
pub use build::{IndexError, build, build_incremental, index_path, load_for};
pub use knn::{Entry, Filter, KnnIndex, Neighbour, PAIR_BYTES};
