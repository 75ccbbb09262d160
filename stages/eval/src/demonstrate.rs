//! The demonstrator's one entry point: the drawn shapes from `demo`, the overhand knot from
//! `knot_demo` (kept apart so that neither module needs the other).

use crate::demo::{DemoConfig, DemoError, Demonstration, Shape, demonstrate_shape};
use crate::knot_demo::demonstrate_knot;

/// Plays the human: a demonstration of `shape` from a straight rope, varied by `seed`.
/// The overhand knot is arranged by hand instead (see [`crate::knot_demo`]): no actions.
pub fn demonstrate(shape: Shape, seed: u64, cfg: &DemoConfig) -> Result<Demonstration, DemoError> {
    match shape {
        Shape::OverhandKnot => demonstrate_knot(seed, cfg),
        _ => demonstrate_shape(shape, seed, cfg),
    }
}
