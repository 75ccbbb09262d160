//! Store write/read throughput beside the plain `parquet` crate doing the same work on the same
//! data, printed as ratios (the machine is shared and noisy; only ratios compare across runs).
//!
//! Throughput is of the Arrow data (its in-memory size), so both sides are measured alike.
//! Figures go to `bench/results/store.json`.

use std::collections::BTreeMap;
use std::time::Instant;

use arrow::array::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use ropeline::synth::{SynthSpec, generate};
use ropeline_benchkit::Results;
use ropeline_schemas::rows::FrameRow;
use ropeline_schemas::{ImageSize, Table};
use ropeline_store::{ScanOptions, Store};
use serde_json::json;

const REPEATS: usize = 3;

fn main() {
    ropeline_benchkit::allocate_like_the_binary();
    let spec = SynthSpec {
        seed: 1,
        episodes: 6,
        steps: 50,
        image: ImageSize::new(240, 240),
        round: 0,
    };
    let rows = generate(spec);
    let batches: Vec<RecordBatch> = rows
        .frames
        .chunks(128)
        .map(|c| FrameRow::to_batch(c).unwrap())
        .collect();
    let mb = batches.iter().map(|b| b.get_array_memory_size()).sum::<usize>() as f64 / 1e6;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "store benchmark: {} frames, {mb:.1} MB of Arrow data, {cores} cores",
        rows.frames.len()
    );

    let dir = tempfile::tempdir().unwrap();
    let mut store_write = f64::MAX;
    let mut raw_write = f64::MAX;
    let mut store_read = f64::MAX;
    let mut raw_read = f64::MAX;
    for r in 0..REPEATS {
        let root = dir.path().join(format!("store{r}"));
        let store = Store::init(root.to_str().unwrap()).unwrap();
        let t = Instant::now();
        let mut txn = store.begin("bench").unwrap();
        txn.write(Table::Frames, 0, &batches, BTreeMap::new()).unwrap();
        let id = txn.commit().unwrap();
        store_write = store_write.min(t.elapsed().as_secs_f64());

        let t = Instant::now();
        let n: usize = store
            .snapshot(id)
            .unwrap()
            .read_table(Table::Frames, &ScanOptions::default())
            .unwrap()
            .iter()
            .map(|b| b.num_rows())
            .sum();
        store_read = store_read.min(t.elapsed().as_secs_f64());
        assert_eq!(n, rows.frames.len());

        // The plain parquet crate: default writer settings, one file, fsync like the store.
        let path = dir.path().join(format!("raw{r}.parquet"));
        let schema = batches[0].schema();
        let t = Instant::now();
        let file = std::fs::File::create(&path).unwrap();
        let mut w = ArrowWriter::try_new(file.try_clone().unwrap(), schema, None).unwrap();
        for b in &batches {
            w.write(b).unwrap();
        }
        w.close().unwrap();
        file.sync_all().unwrap();
        raw_write = raw_write.min(t.elapsed().as_secs_f64());

        let t = Instant::now();
        let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap())
            .unwrap()
            .build()
            .unwrap();
        let n: usize = reader.map(|b| b.unwrap().num_rows()).sum();
        raw_read = raw_read.min(t.elapsed().as_secs_f64());
        assert_eq!(n, rows.frames.len());
    }
    let mut results = Results::new("store");
    results
        .setting("frames", json!(rows.frames.len()))
        .setting("arrow_mb", json!(mb));
    for (what, ours, base) in [("write", store_write, raw_write), ("read", store_read, raw_read)] {
        println!(
            "{what:<12} store {:>8.1} MB/s   raw parquet {:>8.1} MB/s   ratio {:.2}",
            mb / ours,
            mb / base,
            base / ours
        );
        results.row(json!({
            "what": what,
            "store_mb_s": mb / ours,
            "raw_parquet_mb_s": mb / base,
            "ratio": base / ours,
        }));
    }
    results.write();
}
