//! kNN throughput at 60K synthetic transitions for batches of 1, 16 and 256 queries, beside three
//! baselines measured in the same run: the memory bandwidth of a plain parallel read (sum) of the
//! same bytes, the streaming scan (`query_batch_scan`, the path every batch took before the matrix
//! product), and FAISS's exact `IndexFlatL2` on the same vectors as f32 (`bench/knn_ref.py`, in the
//! venv `bench/setup.sh` makes; where that fails the bench says why and goes on without it).
//! FAISS does the same work per query (one 6,144-byte row compared with every index row) under a
//! slightly different metric: the L2 norm of the concatenated pair, where ropeline's is the sum of
//! the before and after images' norms. So only the rates compare, not the neighbours.
//! Figures go to `bench/results/knn.json`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use ropeline_benchkit::{Results, run_reference, shown};
use ropeline_index::{Entry, Filter, KnnIndex, PAIR_BYTES};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Source, Split};
use serde_json::json;

const TRANSITIONS: usize = 60_000;
const BATCHES: [usize; 3] = [1, 16, 256];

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

/// FAISS on the same index rows and queries: per batch, queries per second.
fn run_faiss(data: &[u8], queries: &[u8]) -> Result<Vec<f64>, String> {
    let dir = tempfile::tempdir().map_err(|e| format!("temp dir: {e}"))?;
    let (data_path, query_path) = (dir.path().join("data.u8"), dir.path().join("queries.u8"));
    std::fs::write(&data_path, data).map_err(|e| format!("writing {}: {e}", data_path.display()))?;
    std::fs::write(&query_path, queries).map_err(|e| format!("writing {}: {e}", query_path.display()))?;
    let mut args = vec![
        data_path.into_os_string(),
        query_path.into_os_string(),
        PAIR_BYTES.to_string().into(),
    ];
    args.extend(BATCHES.iter().map(|b| b.to_string().into()));
    let out = run_reference("knn_ref.py", &args)?;
    let version = out["faiss"].as_str().unwrap_or("?");
    println!("knn: FAISS {version} IndexFlatL2 (f32), {} threads", out["threads"]);
    out["results"]
        .as_array()
        .and_then(|rs| {
            rs.iter()
                .map(|r| r["queries_per_s"].as_f64())
                .collect::<Option<Vec<_>>>()
        })
        .ok_or_else(|| "bench/knn_ref.py: no results in its output".to_owned())
}

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut data = vec![0u8; TRANSITIONS * PAIR_BYTES];
    rng.fill_bytes(&mut data);
    let mut queries = vec![0u8; BATCHES[2] * 2 * THUMBNAIL_BYTES];
    rng.fill_bytes(&mut queries);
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
    let faiss = run_faiss(&data, &queries);
    if let Err(e) = &faiss {
        println!("knn: FAISS reference unavailable ({e}); ropeline's figures only");
    }
    let index = KnnIndex::from_parts(1, (0..TRANSITIONS).map(entry).collect(), data).expect("sizes match");
    let pairs: Vec<(&[u8], &[u8])> = queries
        .chunks_exact(2 * THUMBNAIL_BYTES)
        .map(|q| q.split_at(THUMBNAIL_BYTES))
        .collect();
    let mut results = Results::new("knn");
    results
        .setting("transitions", json!(TRANSITIONS))
        .setting("bytes_per_row", json!(PAIR_BYTES))
        .setting("threads", json!(rayon::current_num_threads()))
        .setting("bandwidth_gb_s", json!(bandwidth));
    let filter = Filter::default();
    for (i, batch) in BATCHES.into_iter().enumerate() {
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
        let rate = batch as f64 / secs;
        let faiss_rate = faiss.as_ref().ok().map(|f| f[i]);
        println!(
            "knn: batch {batch:>3}: {rate:>8.1} queries/s, {:>6.2} GB/s of index scanned ({:.2}× bandwidth), {:>7.1} GB/s compared (batch × bytes); scan {:>8.1} queries/s, {:.2}× the scan; FAISS {} queries/s, {} FAISS",
            scanned,
            scanned / bandwidth,
            scanned * batch as f64,
            batch as f64 / scan_secs,
            scan_secs / secs,
            shown(faiss_rate, ""),
            shown(faiss_rate.map(|f| rate / f), "×"),
        );
        results.row(json!({
            "batch": batch,
            "queries_per_s": rate,
            "fraction_of_bandwidth": scanned / bandwidth,
            "scan_queries_per_s": batch as f64 / scan_secs,
            "ratio_to_scan": scan_secs / secs,
            "faiss_queries_per_s": faiss_rate,
            "ratio_to_faiss": faiss_rate.map(|f| rate / f),
        }));
    }
    results.setting("faiss_error", json!(faiss.as_ref().err()));
    results.write();
}
