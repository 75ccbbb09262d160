//! Is an overhand knot tied in the rope? Decided from the rope's true 3D state, exactly.
//!
//! The rope is an open polyline of segment centres, clamped end first. A knot in an open rope is
//! only defined once its ends are joined, so the detector first closes it ([`Closure`]): the clamp
//! closure (the clamped end into the table, the free end drawn out along itself, joined beneath
//! the table) or one far-point closure of the stochastic closure. Which closures the verdict asks,
//! and why a closure that lifts the ends overhead is not one of them, is in [`verdict`]; the pull
//! that tells a knot from a tangle is in [`pull`].
//!
//! Then, on the closed curve:
//!
//! 1. **Projection and crossings.** Every edge is projected onto the table (x, y; the vertical pieces
//!    of the closure project to points and are dropped, as are rope edges of zero projected length).
//!    Each pair of non-adjacent edges that intersect in the plane is a crossing; the strand with the
//!    higher z at the intersection (interpolated linearly along each edge) is over. The crossing's
//!    sign is that of `over × under` (both directions taken along the rope): +1 for a right-handed
//!    crossing, −1 for a left-handed one. Parameters on an edge are half-open, `[0, 1)`, so a
//!    crossing exactly through a vertex is counted once.
//! 2. **Gauss code.** Walking the closed curve from the clamped end, each crossing is met twice, once
//!    over and once under: the sequence of visits is the diagram's Gauss code ([`Diagram`]).
//! 3. **Reduction** ([`Diagram::reduced`]). Reidemeister I: a crossing whose two visits are
//!    consecutive is a kink (a loop with nothing on it) and is removed. Reidemeister II: two crossings
//!    met consecutively twice, over both times at one place and under both at the other, with
//!    opposite signs, are one strand lying across another (a bigon) and are both removed. Repeated
//!    until neither applies. Both are moves on the Gauss diagram that never change the knot; the
//!    reduction only makes the diagram smaller and gives a readable crossing count
//!    ([`KnotReport::reduced_crossings`]: 0 for a rope that merely crosses itself in kinks and
//!    overlaps, 3 for a clean overhand knot). It cannot undo clutter that needs a Reidemeister III
//!    move first, which is why the decision does not rest on it.
//! 4. **Decision by an invariant** ([`Diagram::determinant`]). The knot determinant `|Δ(−1)|` (the
//!    Alexander polynomial at t = −1) is computed exactly from the diagram: with one column per arc
//!    (a piece of the curve from one under-visit to the next) and one row per crossing, the row of a
//!    crossing is `2·over-arc − incoming under-arc − outgoing under-arc` (the Fox 3-colouring
//!    relations); any first minor of this matrix is ± the determinant. It is 1 for the unknot, 3 for
//!    the trefoil (the overhand knot), 5 for the figure-eight, and never even for a knot. Being an
//!    invariant, it gives the same answer however cluttered the diagram is. It is computed on the
//!    unreduced diagram (a genuine planar diagram, for which every first minor is equal) by
//!    elimination modulo two primes near 2⁶², combined by the Chinese remainder theorem: exact for up
//!    to 95 crossings (Hadamard's bound), beyond that only the residues decide.
//!
//! [`KnotReport::is_knotted`] is "determinant odd and greater than 1": certainly knotted. The
//! overhand knot is [`KnotReport::is_overhand`], determinant 3: among knots of up to 7 crossings only
//! the trefoil has it (8₁₉, the (3, 4) torus knot, is the first other knot with determinant 3, far
//! beyond what a 30-segment rope can tie). A knot with determinant 1 (the first has 10 crossings)
//! would be called unknotted.
//!
//! Not handled: the rope's thickness (the centreline is what is analysed, so two strands touching
//! side by side are not a crossing and a strand lying on another is a crossing however little it
//! rises); exactly degenerate projections (a strand exactly over another's centreline, or an end
//! exactly under another strand: then the answer follows the floating-point side they land on, and
//! equal heights at a crossing make the earlier strand over). Non-finite coordinates, and ropes
//! of fewer than two segments, are reported unknotted with no determinant.

use ropeline_sim::RopeState;

pub mod closure;
mod detector;
pub mod pull;
pub mod verdict;

pub use closure::Closure;
pub use detector::{Determinant, Diagram, KnotReport, Visit, analyse_polyline, polyline};
pub use pull::{PullCheck, PullConfig, pull_check, pull_check_state};
pub use verdict::{ClosureShare, KnotVerdict, is_tied_polyline, verdict, verdict_polyline};

/// Whether an overhand knot is tied in the rope by the [`verdict`]: a trefoil under the clamp
/// closure and in a majority of the stochastic closures (the pull check needs a simulator: see
/// [`pull`]).
pub fn has_overhand_knot(state: &RopeState) -> bool {
    is_tied_polyline(&polyline(state))
}

/// The detector's report for a rope state under the clamp closure.
pub fn analyse(state: &RopeState) -> KnotReport {
    analyse_polyline(&polyline(state), Closure::Clamp)
}
