//! `frames::scan_frames`: the frames table read file by file in the caller's order, by the columns
//! a frame reader needs, until the reader has what it wants.

use std::collections::BTreeMap;
use std::ops::ControlFlow;

use ropeline_schemas::rows::FrameRow;
use ropeline_schemas::{ImageSize, Table};
use ropeline_store::frames::scan_frames;
use ropeline_store::{FileEntry, Store};

/// What the test's visitor returns: any error the scan can give converts into the box.
type VisitResult = Result<ControlFlow<()>, Box<dyn std::error::Error>>;

fn frame(i: u32, round: u32) -> FrameRow {
    FrameRow {
        frame_id: format!("feed-f{i}"),
        episode_id: "feed-e00000".into(),
        round,
        captured_at_ns: i64::from(i),
        width: 2 + i,
        height: 1,
        encoding: "rgb8".into(),
        image: vec![i as u8; 3 * (2 + i) as usize],
        depth_encoding: None,
        depth: None,
        rope_pixel_count: 0,
        mask: Vec::new(),
        points_px: Vec::new(),
        thumbnail: vec![0; ropeline_schemas::tables::THUMBNAIL_BYTES],
        source_file_hash: "ab".repeat(32),
        log_offset: 0,
    }
}

/// The ids, sizes, encodings and image bytes `scan_frames` hands out over `files`, stopping once
/// `stop_after` frames were seen.
fn scanned(
    snap: &ropeline_store::Snapshot<'_>,
    files: Vec<&FileEntry>,
    stop_after: usize,
) -> Vec<(String, ImageSize, String, Vec<u8>)> {
    let mut seen = Vec::new();
    scan_frames(snap, files, |_, b| -> VisitResult {
        for i in 0..b.len() {
            let image = b.image(i).expect("no null images were written").to_vec();
            seen.push((b.id(i).to_owned(), b.size(i), b.encoding(i).to_owned(), image));
        }
        Ok(if seen.len() >= stop_after {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        })
    })
    .unwrap();
    seen
}

#[test]
fn the_frames_table_is_read_in_the_callers_file_order_until_the_reader_stops() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::init(dir.path().join("store").to_str().unwrap()).unwrap();
    let mut txn = store.begin("test").unwrap();
    for (round, ids) in [(0, 0..2), (1, 2..3)] {
        let rows: Vec<FrameRow> = ids.map(|i| frame(i, round)).collect();
        txn.write(
            Table::Frames,
            round,
            &[FrameRow::to_batch(&rows).unwrap()],
            BTreeMap::new(),
        )
        .unwrap();
    }
    let snap = store.snapshot(txn.commit().unwrap()).unwrap();
    let mut files: Vec<&FileEntry> = snap.manifest().files_of(Table::Frames).collect();
    files.sort_by_key(|f| f.partition["round"].clone());
    assert_eq!(files.len(), 2);

    let all = scanned(&snap, files.clone(), usize::MAX);
    let ids: Vec<&str> = all.iter().map(|f| f.0.as_str()).collect();
    assert_eq!(ids, ["feed-f0", "feed-f1", "feed-f2"]);
    for (i, (_, size, encoding, image)) in all.iter().enumerate() {
        let want = frame(i as u32, 0);
        assert_eq!(*size, ImageSize::new(want.width, want.height));
        assert_eq!((encoding.as_str(), image), (want.encoding.as_str(), &want.image));
    }

    // The round-1 file first, and nothing read after the reader has its one frame.
    let round_first: Vec<&FileEntry> = files.iter().rev().copied().collect();
    let first = scanned(&snap, round_first, 1);
    let ids: Vec<&str> = first.iter().map(|f| f.0.as_str()).collect();
    assert_eq!(ids, ["feed-f2"]);
}
