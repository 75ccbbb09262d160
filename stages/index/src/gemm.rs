//! Batched exact search as a blocked integer matrix product.
//!
//! For each thumbnail, `‖q − x‖² = ‖q‖² + ‖x‖² − 2 q·x`, and every term is an exact integer (`u8`
//! products summed in `i32` lanes, a thumbnail's dot product in `u32`, norms in `u64`), so the
//! squared distances, their `f64` square roots and hence the neighbours equal the streaming scan's
//! bit for bit. The dot products are computed a tile of the index at a time: the tile's bytes are
//! read from memory once per batch and, one depth slice at a time (small enough for L1),
//! multiplied by every query of the batch in register blocks of [`BLOCK_QUERIES`] queries ×
//! [`BLOCK_ROWS`] rows. Tiles run in parallel with `rayon`; each
//! thread keeps its own top-`k` lists, merged at the end with the scan's ordering (distance, then
//! index), which is a total order, so the merge order cannot change the result.

use rayon::prelude::*;
use ropeline_schemas::tables::THUMBNAIL_BYTES;

use crate::kernel::{BLOCK_QUERIES, BLOCK_ROWS, dot_block, squared_norm};
use crate::neighbour::{Neighbour, PAIR_BYTES, push_top};

/// Index rows per tile: 64 × 6 KiB = 384 KiB, which stays in L2 while the batch passes over it.
const TILE_ROWS: usize = 64;

/// Bytes of depth per pass over a tile: the tile's slice (64 × 512 B = 32 KiB) and a register
/// block of queries (4 × 1 KiB) fit in L1. Divides [`THUMBNAIL_BYTES`], so no slice spans both
/// thumbnails of a pair.
const DEPTH: usize = 512;

const _: () = assert!(THUMBNAIL_BYTES.is_multiple_of(DEPTH));

/// What the product needs of an index: its thumbnail pairs (`PAIR_BYTES` per row), each row's
/// `[‖before‖², ‖after‖²]`, and which rows the query's filter admits.
pub(crate) struct IndexRows<'a> {
    pub data: &'a [u8],
    pub norms: &'a [[u64; 2]],
    pub admits: Box<dyn Fn(usize) -> bool + Sync + 'a>,
}

impl IndexRows<'_> {
    fn len(&self) -> usize {
        self.norms.len()
    }
}

/// The batch widened to `i16` rows of [`PAIR_BYTES`] (current ‖ goal), padded with zero rows to a
/// multiple of [`BLOCK_QUERIES`], with each row's two squared norms.
struct WideQueries {
    rows: Vec<i16>,
    norms: Vec<[u64; 2]>,
    count: usize,
}

impl WideQueries {
    /// `None` when a thumbnail is shorter than [`THUMBNAIL_BYTES`]: the scan compares only the
    /// common prefix then, which the index's full-length norms cannot express.
    fn new(queries: &[(&[u8], &[u8])]) -> Option<Self> {
        let padded = queries.len().div_ceil(BLOCK_QUERIES) * BLOCK_QUERIES;
        let mut rows = vec![0i16; padded * PAIR_BYTES];
        let mut norms = Vec::with_capacity(queries.len());
        for ((cur, goal), row) in queries.iter().zip(rows.chunks_exact_mut(PAIR_BYTES)) {
            let cur = cur.get(..THUMBNAIL_BYTES)?;
            let goal = goal.get(..THUMBNAIL_BYTES)?;
            for (w, &b) in row.iter_mut().zip(cur.iter().chain(goal)) {
                *w = i16::from(b);
            }
            norms.push([squared_norm(cur), squared_norm(goal)]);
        }
        Some(Self {
            rows,
            norms,
            count: queries.len(),
        })
    }

    fn padded_count(&self) -> usize {
        self.rows.len() / PAIR_BYTES
    }

    fn slice(&self, query: usize, from: usize) -> &[i16] {
        &self.rows[query * PAIR_BYTES + from..query * PAIR_BYTES + from + DEPTH]
    }
}

/// The batch's `k` nearest admitted entries per query through the matrix product, or `None` where
/// the batch cannot take this path (see [`WideQueries::new`]) and the caller must scan.
pub(crate) fn query_batch_gemm(index: &IndexRows, queries: &[(&[u8], &[u8])], k: usize) -> Option<Vec<Vec<Neighbour>>> {
    let wide = WideQueries::new(queries)?;
    let empty = || vec![Vec::with_capacity(k + 1); wide.count];
    let tiles = index.len().div_ceil(TILE_ROWS);
    let result = (0..tiles)
        .into_par_iter()
        .fold(empty, |mut tops, tile| {
            scan_tile(index, tile * TILE_ROWS, &wide, k, &mut tops);
            tops
        })
        .reduce(empty, |mut acc, other| {
            for (a, o) in acc.iter_mut().zip(other) {
                for n in o {
                    push_top(a, n, k);
                }
            }
            acc
        });
    Some(result)
}

/// Adds the admitted entries of the tile starting at `first` to every query's top-`k`.
fn scan_tile(index: &IndexRows, first: usize, wide: &WideQueries, k: usize, tops: &mut [Vec<Neighbour>]) {
    let end = (first + TILE_ROWS).min(index.len());
    let rows: Vec<usize> = (first..end).filter(|&i| (index.admits)(i)).collect();
    if rows.is_empty() {
        return;
    }
    let dots = tile_dots(index, &rows, wide);
    let norms = index.norms;
    for (q, top) in tops.iter_mut().enumerate() {
        let [qn_cur, qn_goal] = wide.norms[q];
        for (r, &entry) in rows.iter().enumerate() {
            let [xn_before, xn_after] = norms[entry];
            let [dot_before, dot_after] = dots[q * rows.len() + r].map(u64::from);
            // Never negative: the sum is the exact squared distance.
            let sq_before = qn_cur + xn_before - 2 * dot_before;
            let sq_after = qn_goal + xn_after - 2 * dot_after;
            let distance = (sq_before as f64).sqrt() + (sq_after as f64).sqrt();
            push_top(top, Neighbour { index: entry, distance }, k);
        }
    }
}

/// `dots[q * rows.len() + r] = [current_q · before_r, goal_q · after_r]` for every (padded) query
/// and every row of the tile, one L1-sized depth slice at a time.
fn tile_dots(index: &IndexRows, rows: &[usize], wide: &WideQueries) -> Vec<[u32; 2]> {
    // `u32` holds a whole thumbnail's dot product (at most 3072 · 255² < 2³²) at half the cache of `u64`.
    let mut dots = vec![[0u32; 2]; wide.padded_count() * rows.len()];
    for from in (0..PAIR_BYTES).step_by(DEPTH) {
        let half = from / THUMBNAIL_BYTES;
        let x_slice = |r: usize| &index.data[rows[r] * PAIR_BYTES + from..rows[r] * PAIR_BYTES + from + DEPTH];
        for q0 in (0..wide.padded_count()).step_by(BLOCK_QUERIES) {
            let q: [&[i16]; BLOCK_QUERIES] = std::array::from_fn(|i| wide.slice(q0 + i, from));
            for r0 in (0..rows.len()).step_by(BLOCK_ROWS) {
                // A short last block repeats its last row; the repeat's products are dropped.
                let x: [&[u8]; BLOCK_ROWS] = std::array::from_fn(|c| x_slice((r0 + c).min(rows.len() - 1)));
                let block = dot_block(q, x);
                for (i, brow) in block.iter().enumerate() {
                    for (c, &d) in brow.iter().enumerate().take(rows.len() - r0) {
                        dots[(q0 + i) * rows.len() + r0 + c][half] += d;
                    }
                }
            }
        }
    }
    dots
}
