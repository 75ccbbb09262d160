//! kNN throughput at 60K synthetic transitions for batches of 1, 16 and 256 queries, beside the
//! memory bandwidth of a plain parallel read (sum) of the same bytes and beside the streaming scan
//! (`query_batch_scan`, the path every batch took before the matrix product), both measured in the
//! same run.

use std::hint::black_box;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use ropeline_index::{Entry, Filter, KnnIndex, PAIR_BYTES};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Source, Split};

const TRANSITIONS: usize = 60_000;

fn entry(i: usize) -> Entry {
    Entry {
        transition_id: format!("t{i}"),
        episode_id: format!("e{}", i / 50),
        split: Split::Train,
        round: 0,
        source: Source::Random,
        image_width: 640,
        image_height: 480,
        pick_px_x: 1.0,
        pick_px_y: 1.0,
        theta_rad: 0.0,
        length_m: 0.05,
    }
}

/// Runs `f` until `budget` has passed (at least twice), returning seconds per run.
fn time(budget: Duration, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut runs = 0u32;
    while runs < 2 || start.elapsed() < budget {
        f();
        runs += 1;
    }
    start.elapsed().as_secs_f64() / f64::from(runs)
}

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut data = vec![0u8; TRANSITIONS * PAIR_BYTES];
    rng.fill_bytes(&mut data);
    let bytes = data.len() as f64;
    let read = {
        let data = &data;
        time(Duration::from_secs(2), || {
            let s: u64 = data
                .par_chunks(1 << 20)
                .map(|c| {
                    c.chunks_exact(8)
                        .map(|w| u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]]))
                        .fold(0u64, u64::wrapping_add)
                })
                .reduce(|| 0, u64::wrapping_add);
            black_box(s);
        })
    };
    let bandwidth = bytes / read / 1e9;
    println!(
        "knn: {TRANSITIONS} transitions, {:.0} MB of thumbnails, {} threads",
        bytes / 1e6,
        rayon::current_num_threads()
    );
    println!("knn: memory bandwidth (parallel read+sum of the same bytes): {bandwidth:.2} GB/s");
    let index = KnnIndex::from_parts(1, (0..TRANSITIONS).map(entry).collect(), data).expect("sizes match");
    let mut queries = vec![0u8; 256 * 2 * THUMBNAIL_BYTES];
    rng.fill_bytes(&mut queries);
    let pairs: Vec<(&[u8], &[u8])> = queries
        .chunks_exact(2 * THUMBNAIL_BYTES)
        .map(|q| q.split_at(THUMBNAIL_BYTES))
        .collect();
    let filter = Filter::default();
    for batch in [1usize, 16, 256] {
        let queries = &pairs[..batch];
        assert_eq!(
            index.query_batch(queries, 1, &filter),
            index.query_batch_scan(queries, 1, &filter),
            "the batched path must equal the scan"
        );
        let secs = time(Duration::from_secs(4), || {
            black_box(index.query_batch(queries, 1, &filter));
        });
        let scan_secs = if batch == 1 {
            secs
        } else {
            time(Duration::from_secs(4), || {
                black_box(index.query_batch_scan(queries, 1, &filter));
            })
        };
        let scanned = bytes / secs / 1e9;
        println!(
            "knn: batch {batch:>3}: {:>8.1} queries/s, {:>6.2} GB/s of index scanned ({:.2}× bandwidth), {:>7.1} GB/s compared (batch × bytes); scan {:>8.1} queries/s, {:.2}× the scan",
            batch as f64 / secs,
            scanned,
            scanned / bandwidth,
            scanned * batch as f64,
            batch as f64 / scan_secs,
            scan_secs / secs,
        );
    }
}
