//! The knot verdict: is the open rope tied in an overhand knot, whichever way it is closed?
//!
//! A knot in an open rope is only defined once its ends are joined, and how they are joined can
//! decide the answer: a free end resting inside a loop is threaded through it by a closure that
//! lifts the end straight up, and a strand draped over the clamp is threaded by one that lifts the
//! clamped end. A planner that optimises a single closure finds such states. So the verdict asks
//! two closures that a tangle cannot satisfy together:
//!
//! - (a) the **clamp closure** ([`Closure::Clamp`]): the closure the physical setup gives (the
//!   clamped end into the table, the free end drawn out along itself, joined beneath the table);
//! - (b) the **stochastic closure** of the literature on open chains (Millett, Dobay and Stasiak,
//!   "Linear random knots and their scaling behavior", Macromolecules 38, 2005): both ends joined
//!   to one far point, in each of [`STOCHASTIC_CLOSURES`] directions drawn uniformly on the sphere
//!   from [`CLOSURE_SEED`]; the knot type is the majority over those closures, and its share is
//!   kept ([`ClosureShare`]).
//!
//! The rope is tied ([`KnotVerdict::is_tied`]) when the clamp closure is a trefoil and so are more
//! than half of the stochastic closures. A tied knot is then pulled in the simulator (see
//! [`super::pull`]): a knot jams, a tangle comes undone.
//!
//! Lifting both ends overhead is one direction of the stochastic closure ([`super::closure::UP`]),
//! and not a neutral one: it always passes above the rope, so whatever lies over an end decides
//! the knot.

use ropeline_sim::RopeState;
use serde::{Deserialize, Serialize};

use super::closure::{Closure, random_directions};
use super::detector::{KnotReport, analyse_polyline, polyline};

/// Far-point directions of the stochastic closure (odd, so a majority is always decided).
pub const STOCHASTIC_CLOSURES: usize = 101;

/// Seed of the stochastic closure's directions: fixed, so that every verdict is reproducible.
pub const CLOSURE_SEED: u64 = 0x636c_6f73_7572_6573;

/// How many of a set of closures gave a trefoil.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClosureShare {
    pub trefoils: usize,
    pub closures: usize,
}

impl ClosureShare {
    /// The share of closures that gave a trefoil (0 for no closures).
    pub fn fraction(&self) -> f64 {
        if self.closures == 0 {
            0.0
        } else {
            self.trefoils as f64 / self.closures as f64
        }
    }

    /// Whether more than half of the closures gave a trefoil.
    pub fn is_majority(&self) -> bool {
        2 * self.trefoils > self.closures
    }
}

/// The share of `closures` far-point closures (directions from `seed`) under which the open
/// polyline is a trefoil.
pub fn trefoil_share(points: &[[f64; 3]], closures: usize, seed: u64) -> ClosureShare {
    let trefoils = random_directions(closures, seed)
        .into_iter()
        .filter(|&d| analyse_polyline(points, Closure::FarPoint(d)).is_overhand())
        .count();
    ClosureShare { trefoils, closures }
}

/// Both closures' findings for one rope state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KnotVerdict {
    /// The detector's report under the clamp closure.
    pub clamp: KnotReport,
    /// The stochastic closure's trefoil share.
    pub stochastic: ClosureShare,
}

impl KnotVerdict {
    /// Tied: a trefoil under the clamp closure and in a majority of the stochastic closures.
    pub fn is_tied(&self) -> bool {
        self.clamp.is_overhand() && self.stochastic.is_majority()
    }
}

/// The full verdict on an open polyline (clamped end first).
pub fn verdict_polyline(points: &[[f64; 3]]) -> KnotVerdict {
    KnotVerdict {
        clamp: analyse_polyline(points, Closure::Clamp),
        stochastic: trefoil_share(points, STOCHASTIC_CLOSURES, CLOSURE_SEED),
    }
}

/// The full verdict on a rope state.
pub fn verdict(state: &RopeState) -> KnotVerdict {
    verdict_polyline(&polyline(state))
}

/// Whether [`verdict_polyline`] would call the polyline tied, stopping as soon as the answer is
/// known (the planner asks this of every candidate outcome).
pub fn is_tied_polyline(points: &[[f64; 3]]) -> bool {
    if !analyse_polyline(points, Closure::Clamp).is_overhand() {
        return false;
    }
    let needed = STOCHASTIC_CLOSURES / 2 + 1;
    let mut trefoils = 0;
    for (k, d) in random_directions(STOCHASTIC_CLOSURES, CLOSURE_SEED)
        .into_iter()
        .enumerate()
    {
        if analyse_polyline(points, Closure::FarPoint(d)).is_overhand() {
            trefoils += 1;
            if trefoils >= needed {
                return true;
            }
        }
        if trefoils + (STOCHASTIC_CLOSURES - k - 1) < needed {
            return false;
        }
    }
    false
}
