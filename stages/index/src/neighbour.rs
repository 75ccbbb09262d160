//! What every search path shares: the pair layout, a result and the top-`k` list that orders
//! results by (distance, index), a total order, so merging partial lists in any order gives the
//! same neighbours.

use ropeline_schemas::tables::THUMBNAIL_BYTES;

/// Bytes per indexed transition: the before thumbnail then the after thumbnail.
pub const PAIR_BYTES: usize = 2 * THUMBNAIL_BYTES;

/// One search result: the entry's position in the index and its pair distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub index: usize,
    pub distance: f64,
}

/// Inserts into a sorted top-`k` list (ascending distance, then index).
pub(crate) fn push_top(top: &mut Vec<Neighbour>, n: Neighbour, k: usize) {
    let worse = |a: &Neighbour, b: &Neighbour| (a.distance, a.index) > (b.distance, b.index);
    if top.len() == k && top.last().is_some_and(|last| !worse(last, &n)) {
        return;
    }
    let pos = top.partition_point(|x| !worse(x, &n));
    top.insert(pos, n);
    top.truncate(k);
}
