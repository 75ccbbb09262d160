//! The in-memory index and its exact, parallel, batched search.

use std::sync::OnceLock;

use rayon::prelude::*;
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Action, ActionError, ImageSize, PixelPoint, Source, Split};
use serde::{Deserialize, Serialize};

use crate::gemm::{IndexRows, query_batch_gemm};
use crate::kernel::{squared_l2, squared_norm};
use crate::neighbour::push_top;
pub use crate::neighbour::{Neighbour, PAIR_BYTES};

/// Transitions per block of the scan: each block (256 × 6 KiB = 1.5 MiB) is read once and compared
/// with every query of the batch while it is in cache.
const BLOCK: usize = 256;

/// What the index keeps of one transition besides its thumbnails.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub transition_id: String,
    pub episode_id: String,
    pub split: Split,
    pub round: u32,
    pub source: Source,
    pub image_width: u32,
    pub image_height: u32,
    pub pick_px_x: f32,
    pub pick_px_y: f32,
    pub theta_rad: f64,
    pub length_m: f64,
}

impl Entry {
    /// The transition's recorded action.
    pub fn action(&self) -> Result<Action, ActionError> {
        let size = ImageSize::new(self.image_width, self.image_height);
        let pick = PixelPoint::new(f64::from(self.pick_px_x), f64::from(self.pick_px_y));
        Action::new(size, pick, self.theta_rad, self.length_m)
    }
}

/// Which transitions a query may return; `None` admits all.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filter {
    pub split: Option<Split>,
    pub round: Option<u32>,
    pub source: Option<Source>,
}

impl Filter {
    pub fn admits(&self, e: &Entry) -> bool {
        self.split.is_none_or(|s| s == e.split)
            && self.round.is_none_or(|r| r == e.round)
            && self.source.is_none_or(|s| s == e.source)
    }
}

/// Batches at least this large go through the matrix product ([`crate::gemm`]); smaller ones
/// (a single query) stream the index once, which is bound by memory bandwidth, not arithmetic.
const MIN_GEMM_BATCH: usize = 2;

/// Thumbnail pairs of one snapshot's transitions.
#[derive(Debug, Clone, PartialEq)]
pub struct KnnIndex {
    pub(crate) snapshot: u64,
    pub(crate) entries: Vec<Entry>,
    pub(crate) data: Vec<u8>,
    pub(crate) norms: RowNorms,
}

/// Each entry's `[‖before‖², ‖after‖²]`, computed on the first batched query and kept: derived
/// from `data` alone, so it is not saved (the file format is unchanged) and never compared.
#[derive(Clone, Default)]
pub(crate) struct RowNorms(OnceLock<Vec<[u64; 2]>>);

impl PartialEq for RowNorms {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for RowNorms {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let state = if self.0.get().is_some() {
            "computed"
        } else {
            "not yet computed"
        };
        write!(f, "RowNorms({state})")
    }
}

impl KnnIndex {
    /// An index of `entries` whose thumbnail pairs are `data` (`entries.len() * PAIR_BYTES` bytes).
    pub fn from_parts(snapshot: u64, entries: Vec<Entry>, data: Vec<u8>) -> Option<Self> {
        (data.len() == entries.len() * PAIR_BYTES).then_some(Self {
            snapshot,
            entries,
            data,
            norms: RowNorms::default(),
        })
    }

    /// Each entry's `[‖before‖², ‖after‖²]`, computed in parallel on first use.
    pub(crate) fn row_norms(&self) -> &[[u64; 2]] {
        self.norms.0.get_or_init(|| {
            self.data
                .par_chunks_exact(PAIR_BYTES)
                .map(|p| {
                    let (before, after) = p.split_at(THUMBNAIL_BYTES);
                    [squared_norm(before), squared_norm(after)]
                })
                .collect()
        })
    }

    /// The view of this index the matrix product works on: thumbnails, norms and what `filter` admits.
    fn rows<'a>(&'a self, filter: &'a Filter) -> IndexRows<'a> {
        IndexRows {
            data: &self.data,
            norms: self.row_norms(),
            admits: Box::new(move |i| filter.admits(&self.entries[i])),
        }
    }

    pub fn snapshot(&self) -> u64 {
        self.snapshot
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The before and after thumbnails of entry `i`.
    pub fn pair(&self, i: usize) -> (&[u8], &[u8]) {
        let p = &self.data[i * PAIR_BYTES..(i + 1) * PAIR_BYTES];
        p.split_at(THUMBNAIL_BYTES)
    }

    /// The `k` nearest admitted transitions to one (current, goal) query, nearest first.
    pub fn query(&self, current: &[u8], goal: &[u8], k: usize, filter: &Filter) -> Vec<Neighbour> {
        self.query_batch_scan(&[(current, goal)], k, filter)
            .pop()
            .unwrap_or_default()
    }

    /// The `k` nearest admitted transitions for each query, nearest first; ties go to the earlier
    /// entry. Thumbnails shorter than [`THUMBNAIL_BYTES`] compare only their common prefix.
    ///
    /// Batches go through an exact integer matrix product ([`crate::gemm`]) whose neighbours and
    /// distances equal [`Self::query_batch_scan`]'s exactly; a single query, or a batch with a
    /// short thumbnail, is scanned.
    pub fn query_batch(&self, queries: &[(&[u8], &[u8])], k: usize, filter: &Filter) -> Vec<Vec<Neighbour>> {
        let k = k.max(1);
        if queries.len() >= MIN_GEMM_BATCH
            && let Some(found) = query_batch_gemm(&self.rows(filter), queries, k)
        {
            return found;
        }
        self.query_batch_scan(queries, k, filter)
    }

    /// [`Self::query_batch`] by streaming the index once and comparing each block with every query:
    /// the reference the matrix product must equal, and the faster path for one query.
    pub fn query_batch_scan(&self, queries: &[(&[u8], &[u8])], k: usize, filter: &Filter) -> Vec<Vec<Neighbour>> {
        let k = k.max(1);
        let empty = || vec![Vec::new(); queries.len()];
        self.data
            .par_chunks(BLOCK * PAIR_BYTES)
            .enumerate()
            .map(|(b, block)| self.scan_block(b * BLOCK, block, queries, k, filter))
            .reduce(empty, |mut acc, other| {
                for (a, o) in acc.iter_mut().zip(other) {
                    for n in o {
                        push_top(a, n, k);
                    }
                }
                acc
            })
    }

    fn scan_block(
        &self,
        first: usize,
        block: &[u8],
        queries: &[(&[u8], &[u8])],
        k: usize,
        filter: &Filter,
    ) -> Vec<Vec<Neighbour>> {
        let mut out = vec![Vec::with_capacity(k + 1); queries.len()];
        for (off, pair) in block.chunks_exact(PAIR_BYTES).enumerate() {
            let index = first + off;
            if !filter.admits(&self.entries[index]) {
                continue;
            }
            let (before, after) = pair.split_at(THUMBNAIL_BYTES);
            for (top, (cur, goal)) in out.iter_mut().zip(queries) {
                let distance = pair_distance(before, after, cur, goal);
                push_top(top, Neighbour { index, distance }, k);
            }
        }
        out
    }
}

/// `‖before − current‖₂ + ‖after − goal‖₂`.
pub fn pair_distance(before: &[u8], after: &[u8], current: &[u8], goal: &[u8]) -> f64 {
    (squared_l2(before, current) as f64).sqrt() + (squared_l2(after, goal) as f64).sqrt()
}
