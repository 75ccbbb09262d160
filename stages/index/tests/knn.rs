//! The kNN index against a brute-force reference, and on a real store.

use std::collections::BTreeMap;

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_index::{Entry, Filter, IndexError, KnnIndex, PAIR_BYTES, build, build_incremental, load_for};
use ropeline_schemas::rows::{FrameRow, TransitionRow};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Source, Split, Table};
use ropeline_store::Store;

fn entry(i: usize) -> Entry {
    Entry {
        transition_id: format!("t{i}"),
        episode_id: format!("e{}", i / 10),
        split: if i.is_multiple_of(5) { Split::Val } else { Split::Train },
        round: (i % 3) as u32,
        source: if i.is_multiple_of(7) {
            Source::Active
        } else {
            Source::Random
        },
        image_width: 640,
        image_height: 480,
        pick_px_x: 10.0 + i as f32,
        pick_px_y: 20.0,
        theta_rad: 1.0,
        length_m: 0.05,
    }
}

fn random_index(n: usize, seed: u64) -> KnnIndex {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = vec![0u8; n * PAIR_BYTES];
    rng.fill_bytes(&mut data);
    KnnIndex::from_parts(1, (0..n).map(entry).collect(), data).unwrap()
}

/// The reference: every distance in f64 from the plain definition, sorted.
fn brute(index: &KnnIndex, cur: &[u8], goal: &[u8], k: usize, filter: &Filter) -> Vec<(usize, f64)> {
    let l2 = |a: &[u8], b: &[u8]| {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let mut all: Vec<(usize, f64)> = (0..index.len())
        .filter(|&i| filter.admits(&index.entries()[i]))
        .map(|i| {
            let (b, a) = index.pair(i);
            (i, l2(b, cur) + l2(a, goal))
        })
        .collect();
    all.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
    all.truncate(k);
    all
}

#[test]
fn matches_brute_force_on_random_data() {
    let index = random_index(600, 7);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let queries: Vec<(Vec<u8>, Vec<u8>)> = (0..12)
        .map(|q| {
            if q % 4 == 0 {
                let (b, a) = index.pair(q * 13);
                (b.to_vec(), a.to_vec())
            } else {
                let mut c = vec![0u8; THUMBNAIL_BYTES];
                let mut g = vec![0u8; THUMBNAIL_BYTES];
                rng.fill_bytes(&mut c);
                rng.fill_bytes(&mut g);
                (c, g)
            }
        })
        .collect();
    let refs: Vec<(&[u8], &[u8])> = queries.iter().map(|(c, g)| (c.as_slice(), g.as_slice())).collect();
    let filters = [
        Filter::default(),
        Filter {
            split: Some(Split::Train),
            ..Filter::default()
        },
        Filter {
            round: Some(2),
            source: Some(Source::Random),
            ..Filter::default()
        },
    ];
    for filter in &filters {
        let wants: Vec<Vec<(usize, f64)>> = refs.iter().map(|(c, g)| brute(&index, c, g, 300, filter)).collect();
        for k in [1, 5, 300] {
            let batch = index.query_batch(&refs, k, filter);
            for (((c, g), got), want) in refs.iter().zip(&batch).zip(&wants) {
                let want = &want[..k.min(want.len())];
                let got: Vec<(usize, f64)> = got.iter().map(|n| (n.index, n.distance)).collect();
                assert_eq!(got.len(), want.len());
                for (x, y) in got.iter().zip(want) {
                    assert_eq!(x.0, y.0);
                    assert!((x.1 - y.1).abs() < 1e-9, "{x:?} vs {y:?}");
                }
                assert_eq!(index.query(c, g, k, filter).len(), got.len());
            }
        }
    }
    let (b, a) = index.pair(13);
    assert_eq!(index.query(b, a, 1, &Filter::default())[0].distance, 0.0);
}

fn thumb(i: usize) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(i as u64 + 100);
    let mut t = vec![0u8; THUMBNAIL_BYTES];
    rng.fill_bytes(&mut t);
    t
}

fn frame(i: usize) -> FrameRow {
    FrameRow {
        frame_id: format!("f{i}"),
        episode_id: "e0".into(),
        round: 0,
        captured_at_ns: i as i64,
        width: 4,
        height: 2,
        encoding: "rgb8".into(),
        image: vec![1; 24],
        depth_encoding: None,
        depth: None,
        rope_pixel_count: 3,
        mask: vec![0b101],
        points_px: vec![1.0, 2.0],
        thumbnail: thumb(i),
        source_file_hash: "cd".repeat(32),
        log_offset: 0,
    }
}

fn transition(i: usize) -> TransitionRow {
    TransitionRow {
        transition_id: format!("t{i}"),
        episode_id: "e0".into(),
        round: 0,
        step: i as u32,
        action_id: i as u64,
        source: "random".into(),
        split: if i.is_multiple_of(4) {
            "val".into()
        } else {
            "train".into()
        },
        before_frame_id: format!("f{i}"),
        after_frame_id: format!("f{}", i + 1),
        image_width: 640,
        image_height: 480,
        pick_px_x: 100.0 + i as f32,
        pick_px_y: 200.0,
        drop_px_x: 0.0,
        drop_px_y: 0.0,
        pick_m_x: 0.0,
        pick_m_y: 0.0,
        theta_rad: 0.5,
        length_m: 0.07,
        pick_class: 0,
        theta_bin: 0,
        length_bin: 0,
        started_at_ns: 0,
        settled_at_ns: 0,
        source_file_hash: "ab".repeat(32),
        request_log_offset: 0,
        result_log_offset: 0,
        rope_displacement_px: 3.0,
        pick_missed_rope: false,
        barely_moved: false,
        rope_left_workspace: false,
        frozen_frame: false,
        slipped: false,
    }
}

fn write(store: &Store, frames: std::ops::Range<usize>, transitions: std::ops::Range<usize>) {
    let mut tx = store.begin("test").unwrap();
    let f: Vec<FrameRow> = frames.map(frame).collect();
    let t: Vec<TransitionRow> = transitions.map(transition).collect();
    tx.write(Table::Frames, 0, &[FrameRow::to_batch(&f).unwrap()], BTreeMap::new())
        .unwrap();
    tx.write(
        Table::Transitions,
        0,
        &[TransitionRow::to_batch(&t).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    tx.commit().unwrap();
}

#[test]
fn store_index_finds_itself_refuses_other_snapshots_and_builds_incrementally() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("store");
    let store = Store::init(root.to_str().unwrap()).unwrap();
    write(&store, 0..11, 0..10);
    let idx_dir = dir.path().join("idx");
    let snap = store.latest_snapshot().unwrap();
    let first = build(&snap).unwrap();
    assert_eq!(first.len(), 10);
    first.save(&idx_dir).unwrap();
    let loaded = load_for(&idx_dir, snap.id().0).unwrap();
    assert_eq!(loaded, first);
    for (i, e) in loaded.entries().iter().enumerate() {
        let (b, a) = loaded.pair(i);
        assert_eq!(
            b,
            thumb(i + (e.transition_id[1..].parse::<usize>().unwrap() - i)).as_slice()
        );
        let hit = loaded.query(b, a, 1, &Filter::default())[0];
        assert_eq!((hit.index, hit.distance), (i, 0.0));
        assert_eq!(
            loaded.entries()[hit.index].action().unwrap().pick().x,
            f64::from(e.pick_px_x)
        );
    }

    write(&store, 11..21, 10..20);
    let snap2 = store.latest_snapshot().unwrap();
    match load_for(&idx_dir, snap2.id().0) {
        Err(IndexError::StaleSnapshot { found, wanted, .. }) => {
            assert_eq!((found, wanted), (snap.id().0, snap2.id().0))
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    let full = build(&snap2).unwrap();
    let incr = build_incremental(&snap2, Some(loaded)).unwrap();
    let key = |ix: &KnnIndex| {
        let mut v: Vec<(String, Vec<u8>)> = (0..ix.len())
            .map(|i| {
                (
                    ix.entries()[i].transition_id.clone(),
                    [ix.pair(i).0, ix.pair(i).1].concat(),
                )
            })
            .collect();
        v.sort();
        v
    };
    assert_eq!(incr.len(), 20);
    assert_eq!(key(&incr), key(&full));
    assert_eq!(incr.snapshot(), full.snapshot());
    incr.save(&idx_dir).unwrap();
    assert!(load_for(&idx_dir, snap2.id().0).is_ok());
    let train = Filter {
        split: Some(Split::Train),
        ..Filter::default()
    };
    let (b, a) = incr.pair(0);
    assert!(
        incr.query(b, a, 20, &train)
            .iter()
            .all(|n| incr.entries()[n.index].split == Split::Train)
    );
}

/// An index whose every third entry copies an earlier one, so equal distances (ties) are common.
fn index_with_duplicates(n: usize, seed: u64) -> KnnIndex {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut data = vec![0u8; n * PAIR_BYTES];
    rng.fill_bytes(&mut data);
    for i in (3..n).step_by(3) {
        let source = rng.random_range(0..i);
        data.copy_within(source * PAIR_BYTES..(source + 1) * PAIR_BYTES, i * PAIR_BYTES);
    }
    KnnIndex::from_parts(1, (0..n).map(entry).collect(), data).unwrap()
}

/// Queries mixing copies of index entries (distance 0 and ties), repeated queries and random ones.
fn mixed_queries(index: &KnnIndex, count: usize, seed: u64) -> Vec<(Vec<u8>, Vec<u8>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|q| match q % 4 {
            0 => {
                let (b, a) = index.pair(rng.random_range(0..index.len()));
                (b.to_vec(), a.to_vec())
            }
            1 if q > 4 => {
                let (b, _) = index.pair(rng.random_range(0..index.len()));
                (b.to_vec(), vec![0; THUMBNAIL_BYTES])
            }
            _ => {
                let mut c = vec![0u8; THUMBNAIL_BYTES];
                let mut g = vec![0u8; THUMBNAIL_BYTES];
                rng.fill_bytes(&mut c);
                rng.fill_bytes(&mut g);
                (c, g)
            }
        })
        .collect()
}

#[test]
fn batched_matrix_product_equals_the_scan_exactly_with_ties_and_filters() {
    // Small, as this crate's tests build unoptimised; 130 rows make three 64-row tiles, the last short.
    let index = index_with_duplicates(130, 21);
    let queries = mixed_queries(&index, 257, 22);
    let refs: Vec<(&[u8], &[u8])> = queries.iter().map(|(c, g)| (c.as_slice(), g.as_slice())).collect();
    let filters = [
        Filter::default(),
        Filter {
            split: Some(Split::Val),
            ..Filter::default()
        },
        Filter {
            round: Some(1),
            source: Some(Source::Random),
            ..Filter::default()
        },
        Filter {
            round: Some(7),
            ..Filter::default()
        },
    ];
    let mut ties = 0;
    for filter in &filters {
        for batch in [1usize, 2, 3, 16, 257] {
            for k in [1usize, 7, 200] {
                let got = index.query_batch(&refs[..batch], k, filter);
                let want = index.query_batch_scan(&refs[..batch], k, filter);
                assert_eq!(got, want, "batch {batch}, k {k}, {filter:?}");
                for ((c, g), found) in refs[..batch].iter().zip(&got).step_by(16) {
                    assert_eq!(&index.query(c, g, k, filter), found);
                }
                ties += got
                    .iter()
                    .flat_map(|top| top.windows(2))
                    .filter(|w| w[0].distance == w[1].distance)
                    .count();
            }
        }
    }
    assert!(ties > 0, "the data must exercise tie-breaking");
    let (c, g) = refs[5];
    let brute_force = brute(&index, c, g, 40, &filters[1]);
    let batched = &index.query_batch(&refs[..8], 40, &filters[1])[5];
    let batched: Vec<(usize, f64)> = batched.iter().map(|n| (n.index, n.distance)).collect();
    // Squared distances are integers below 2⁵³, so even the f64 reference is exact.
    assert_eq!(batched, brute_force);
}

#[test]
fn batches_with_short_or_long_thumbnails_match_the_scan() {
    let index = index_with_duplicates(130, 31);
    let queries = mixed_queries(&index, 6, 32);
    let long: Vec<Vec<u8>> = queries.iter().map(|(c, _)| [c.as_slice(), &[9; 40]].concat()).collect();
    let mut refs: Vec<(&[u8], &[u8])> = queries
        .iter()
        .zip(&long)
        .map(|((_, g), l)| (l.as_slice(), g.as_slice()))
        .collect();
    assert_eq!(
        index.query_batch(&refs, 7, &Filter::default()),
        index.query_batch_scan(&refs, 7, &Filter::default())
    );
    refs[2].1 = &queries[2].1[..100];
    assert_eq!(
        index.query_batch(&refs, 7, &Filter::default()),
        index.query_batch_scan(&refs, 7, &Filter::default())
    );
}
