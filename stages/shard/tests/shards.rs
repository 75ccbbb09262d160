//! Shard sets built from small synthetic stores: contents, determinism, no-op rebuilds, the
//! data-parallel reader, corruption and undecodable frames.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use ropeline_schemas::rows::{FrameRow, TransitionRow};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{
    Action, ActionGrid, DiscreteAction, ImageSize, LengthBin, PickClass, PickRegion, PixelPoint, Source, Split, Table,
    ThetaBin,
};
use ropeline_shard::{PickGrid, ReadOptions, Sample, ShardConfig, ShardError, ShardSet, build};
use ropeline_store::Store;
use ropeline_vision::resize_rgb;

const W: u32 = 12;
const H: u32 = 8;
const JPEG: &[u8] = include_bytes!("data/solid-8x8.jpg");

fn frame(id: &str, episode: &str, encoding: &str, width: u32, height: u32, image: Vec<u8>) -> FrameRow {
    FrameRow {
        frame_id: id.into(),
        episode_id: episode.into(),
        round: 0,
        captured_at_ns: 0,
        width,
        height,
        encoding: encoding.into(),
        image,
        depth_encoding: None,
        depth: None,
        rope_pixel_count: 0,
        mask: vec![0; (width * height).div_ceil(8) as usize],
        points_px: vec![],
        thumbnail: vec![0; THUMBNAIL_BYTES],
        source_file_hash: "h".repeat(64),
        log_offset: 0,
    }
}

/// A W×H image unique to frame `k`: a gradient with a per-frame offset.
fn pattern(k: u32) -> Vec<u8> {
    (0..H)
        .flat_map(|y| (0..W).flat_map(move |x| [(k * 7 + x * 20) as u8, (k * 3 + y * 30) as u8, (k * 11) as u8]))
        .collect()
}

fn png_bytes(rgb: &[u8], w: u32, h: u32) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(rgb).unwrap();
    out
}

#[allow(clippy::too_many_arguments)]
fn transition(
    id: &str,
    episode: &str,
    split: Split,
    source: Source,
    before: &str,
    after: &str,
    k: u32,
) -> TransitionRow {
    TransitionRow {
        transition_id: id.into(),
        episode_id: episode.into(),
        round: 0,
        step: k,
        action_id: u64::from(k),
        source: source.as_str().into(),
        split: split.as_str().into(),
        before_frame_id: before.into(),
        after_frame_id: after.into(),
        image_width: W,
        image_height: H,
        pick_px_x: 1.0,
        pick_px_y: 1.0,
        drop_px_x: 2.0,
        drop_px_y: 2.0,
        pick_m_x: 0.0,
        pick_m_y: 0.0,
        theta_rad: 0.1,
        length_m: 0.05,
        pick_class: (k * 37 % 400) as u16,
        theta_bin: (k % 36) as u8,
        length_bin: (k % 10) as u8,
        started_at_ns: 0,
        settled_at_ns: 1,
        source_file_hash: "h".repeat(64),
        request_log_offset: 0,
        result_log_offset: 0,
        rope_displacement_px: 3.0,
        pick_missed_rope: k % 9 == 4,
        barely_moved: k % 11 == 5,
        rope_left_workspace: false,
        frozen_frame: false,
        slipped: false,
    }
}

/// The store's rows, with the decoded W×H image of every frame.
struct Fixture {
    transitions: Vec<TransitionRow>,
    images: HashMap<String, Vec<u8>>,
}

/// `episodes` episodes of `steps` transitions; episode e is in val when e % 4 == 1; sources cycle
/// random, active, random, demo by episode. Every 5th frame is stored as PNG.
fn make_store(root: &Path, episodes: u32, steps: u32) -> (Store, Fixture) {
    make_store_with_picks(root, episodes, steps, &|_, _| (1.0, 1.0))
}

/// [`make_store`] with the pick of episode `e`'s step `s` at `pick(e, s)`, pixels.
fn make_store_with_picks(
    root: &Path,
    episodes: u32,
    steps: u32,
    pick: &dyn Fn(u32, u32) -> (f32, f32),
) -> (Store, Fixture) {
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let (mut frames, mut transitions, mut images) = (Vec::new(), Vec::new(), HashMap::new());
    let mut k = 0u32;
    for e in 0..episodes {
        let episode = format!("ep{e:03}");
        let split = if e % 4 == 1 { Split::Val } else { Split::Train };
        let source = [Source::Random, Source::Active, Source::Random, Source::Demo][e as usize % 4];
        for f in 0..=steps {
            let id = format!("{episode}-f{f:03}");
            let px = pattern(e * 100 + f);
            if (e + f) % 5 == 0 {
                frames.push(frame(&id, &episode, "png", W, H, png_bytes(&px, W, H)));
            } else {
                frames.push(frame(&id, &episode, "rgb8", W, H, px.clone()));
            }
            images.insert(id, px);
        }
        for s in 0..steps {
            let before = format!("{episode}-f{s:03}");
            let after = format!("{episode}-f{:03}", s + 1);
            let mut t = transition(
                &format!("{episode}-t{s:03}"),
                &episode,
                split,
                source,
                &before,
                &after,
                k,
            );
            t.step = s;
            (t.pick_px_x, t.pick_px_y) = pick(e, s);
            transitions.push(t);
            k += 1;
        }
    }
    write(&store, &frames, &transitions);
    (store, Fixture { transitions, images })
}

fn write(store: &Store, frames: &[FrameRow], transitions: &[TransitionRow]) {
    let mut tx = store.begin("test").unwrap();
    // Two frame files, so the build streams more than one.
    let half = frames.len() / 2;
    for part in [&frames[..half], &frames[half..]] {
        tx.write(Table::Frames, 0, &[FrameRow::to_batch(part).unwrap()], BTreeMap::new())
            .unwrap();
    }
    tx.write(
        Table::Transitions,
        0,
        &[TransitionRow::to_batch(transitions).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    tx.commit().unwrap();
}

fn cfg(input_size: u32, samples_per_shard: u32, seed: u64) -> ShardConfig {
    ShardConfig {
        input_size,
        samples_per_shard,
        seed,
        ..ShardConfig::default()
    }
}

fn read_all(set: &ShardSet, split: Split, opts: &ReadOptions) -> Vec<Sample> {
    set.reader(split, opts).unwrap().map(|s| s.unwrap()).collect()
}

fn ids(samples: &[Sample]) -> Vec<String> {
    samples.iter().map(|s| s.transition_id.clone()).collect()
}

fn label_of(t: &TransitionRow) -> DiscreteAction {
    DiscreteAction {
        pick: PickClass::new(u32::from(t.pick_class)).unwrap(),
        theta: ThetaBin::new(u32::from(t.theta_bin)).unwrap(),
        length: LengthBin::new(u32::from(t.length_bin)).unwrap(),
    }
}

/// Where the row's continuous action lies inside its labels' bins (clamped to them).
fn offsets_of(t: &TransitionRow) -> ropeline_schemas::BinOffsets {
    let image = ImageSize::new(t.image_width, t.image_height);
    let pick = PixelPoint::new(f64::from(t.pick_px_x), f64::from(t.pick_px_y));
    let action = Action::new(image, pick, t.theta_rad, t.length_m).unwrap();
    ActionGrid::new(image).offsets(&action, &label_of(t))
}

fn flagged(t: &TransitionRow) -> bool {
    t.pick_missed_rope || t.barely_moved || t.rope_left_workspace || t.frozen_frame || t.slipped
}

#[test]
fn shards_hold_every_filtered_transition_once_with_its_labels_and_resized_images() {
    let dir = tempfile::tempdir().unwrap();
    let (store, fx) = make_store(&dir.path().join("store"), 8, 6);
    let snap = store.latest_snapshot().unwrap();
    for exclude_flagged in [false, true] {
        let c = ShardConfig {
            exclude_flagged,
            ..cfg(4, 5, 3)
        };
        let out = build(&snap, &c, &dir.path().join("shards")).unwrap();
        assert!(out.created);
        let set = out.set;
        let m = set.manifest();
        assert_eq!(m.snapshot, snap.id().0);
        assert_eq!(m.resize, "area-average");
        assert!(m.skipped.is_empty(), "{:?}", m.skipped);
        let by_id: HashMap<&str, &TransitionRow> =
            fx.transitions.iter().map(|t| (t.transition_id.as_str(), t)).collect();
        let mut total_flagged = 0;
        for split in [Split::Train, Split::Val] {
            let want: BTreeSet<String> = fx
                .transitions
                .iter()
                .filter(|t| t.split == split.as_str() && t.source != "demo")
                .filter(|t| {
                    total_flagged += usize::from(flagged(t));
                    !(exclude_flagged && flagged(t))
                })
                .map(|t| t.transition_id.clone())
                .collect();
            assert!(!want.is_empty());
            let samples = read_all(&set, split, &ReadOptions::default());
            let got: BTreeSet<String> = ids(&samples).into_iter().collect();
            assert_eq!(got.len(), samples.len(), "a transition appears twice");
            assert_eq!(got, want, "{split:?}");
            assert_eq!(set.samples(split), want.len() as u64);
            // Fixed-size shards, the last one short.
            let shards = &m.split(split).shards;
            assert_eq!(shards.len(), want.len().div_ceil(5));
            for (j, s) in shards.iter().enumerate() {
                let expect = if j + 1 < shards.len() { 5 } else { want.len() - 5 * j };
                assert_eq!(s.samples as usize, expect);
            }
            for s in &samples {
                let t = by_id[s.transition_id.as_str()];
                assert_eq!(s.label, label_of(t));
                assert_eq!(s.offsets, offsets_of(t));
                assert_eq!(
                    s.before,
                    resize_rgb(&fx.images[&t.before_frame_id], ImageSize::new(W, H), 4)
                );
                assert_eq!(
                    s.after,
                    resize_rgb(&fx.images[&t.after_frame_id], ImageSize::new(W, H), 4)
                );
                assert_eq!(s.before.len(), 4 * 4 * 3);
            }
        }
        let f = &m.filtered;
        assert_eq!(f.transitions, 48);
        assert_eq!(f.other_source, 12);
        if exclude_flagged {
            assert!(f.flagged > 0);
            assert_eq!(f.flagged as usize, total_flagged);
        } else {
            assert_eq!(f.flagged, 0);
        }
        assert_eq!(f.kept, set.samples(Split::Train) + set.samples(Split::Val));
    }
}

#[test]
fn sources_filter_and_normalise() {
    let dir = tempfile::tempdir().unwrap();
    let (store, fx) = make_store(&dir.path().join("store"), 8, 3);
    let snap = store.latest_snapshot().unwrap();
    let demo = ShardConfig {
        sources: vec![Source::Demo],
        ..cfg(4, 4, 0)
    };
    let set = build(&snap, &demo, &dir.path().join("shards")).unwrap().set;
    let all: Vec<Sample> = [Split::Train, Split::Val]
        .into_iter()
        .flat_map(|s| read_all(&set, s, &ReadOptions::default()))
        .collect();
    let want = fx.transitions.iter().filter(|t| t.source == "demo").count();
    assert_eq!(all.len(), want);
    // The order of sources does not change the set.
    let a = ShardConfig {
        sources: vec![Source::Active, Source::Random],
        ..cfg(4, 4, 0)
    };
    let b = ShardConfig {
        sources: vec![Source::Random, Source::Active, Source::Random],
        ..cfg(4, 4, 0)
    };
    assert_eq!(ropeline_shard::set_id(1, &a), ropeline_shard::set_id(1, &b));
    assert_ne!(ropeline_shard::set_id(1, &a), ropeline_shard::set_id(2, &a));
    assert_ne!(ropeline_shard::set_id(1, &a), ropeline_shard::set_id(1, &cfg(8, 4, 0)));
    let bad = ShardConfig {
        sources: vec![],
        ..cfg(4, 4, 0)
    };
    assert!(matches!(
        build(&snap, &bad, &dir.path().join("shards")),
        Err(ShardError::BadConfig(_))
    ));
}

fn files_of(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect()
}

#[test]
fn rebuilding_is_byte_identical_and_an_unchanged_set_is_a_noop() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 6, 5);
    let snap = store.latest_snapshot().unwrap();
    let c = cfg(6, 4, 9);
    let first = build(&snap, &c, &dir.path().join("a")).unwrap();
    assert!(first.created);
    let manifest_path = first.set.dir().join("manifest.json");
    let before = std::fs::read(&manifest_path).unwrap();
    let second = build(&snap, &c, &dir.path().join("a")).unwrap();
    assert!(!second.created, "an identical set existed");
    assert_eq!(second.set.id(), first.set.id());
    assert_eq!(
        std::fs::read(&manifest_path).unwrap(),
        before,
        "the no-op rewrote the manifest"
    );
    // Nothing but the set is left under the root (no temporary directories).
    let entries: Vec<_> = std::fs::read_dir(dir.path().join("a")).unwrap().collect();
    assert_eq!(entries.len(), 1);

    let other = build(&snap, &c, &dir.path().join("b")).unwrap();
    assert!(other.created);
    assert_eq!(other.set.id(), first.set.id());
    let (fa, fb) = (files_of(first.set.dir()), files_of(other.set.dir()));
    assert!(fa.len() >= 4);
    assert_eq!(fa, fb, "two builds of the same snapshot and config differ");
    assert_eq!(first.set.manifest().train, other.set.manifest().train);
}

#[test]
fn a_different_seed_permutes_differently() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 6, 8);
    let snap = store.latest_snapshot().unwrap();
    let root = dir.path().join("shards");
    let a = build(&snap, &cfg(4, 7, 1), &root).unwrap().set;
    let b = build(&snap, &cfg(4, 7, 2), &root).unwrap().set;
    assert_ne!(a.id(), b.id());
    let (ia, ib) = (
        ids(&read_all(&a, Split::Train, &ReadOptions::default())),
        ids(&read_all(&b, Split::Train, &ReadOptions::default())),
    );
    assert_ne!(ia, ib);
    let (mut sa, mut sb) = (ia.clone(), ib);
    sa.sort();
    sb.sort();
    assert_eq!(sa, sb);
    assert_ne!(ia, sa, "the stored order is not shuffled");
}

#[test]
fn ranks_partition_the_samples_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 8, 5);
    let snap = store.latest_snapshot().unwrap();
    let root = dir.path().join("shards");
    for per_shard in [1, 2, 3, 4, 7, 30, 100] {
        let set = build(&snap, &cfg(4, per_shard, 5), &root).unwrap().set;
        for split in [Split::Train, Split::Val] {
            let all: BTreeSet<String> = ids(&read_all(&set, split, &ReadOptions::default()))
                .into_iter()
                .collect();
            assert_eq!(all.len() as u64, set.samples(split));
            for epoch_shuffle in [None, Some(11)] {
                let mut union = BTreeSet::new();
                let mut total = 0;
                for rank in 0..3 {
                    let opts = ReadOptions {
                        rank,
                        world_size: 3,
                        epoch_shuffle,
                        prefetch_shards: 1,
                    };
                    let reader = set.reader(split, &opts).unwrap();
                    let len = reader.len();
                    let got: Vec<String> = reader.map(|s| s.unwrap().transition_id).collect();
                    assert_eq!(got.len() as u64, len, "len() of rank {rank}");
                    total += got.len();
                    union.extend(got);
                }
                assert_eq!(total, all.len(), "ranks overlap ({per_shard} per shard)");
                assert_eq!(union, all, "ranks miss samples ({per_shard} per shard)");
            }
        }
    }
    let set = build(&snap, &cfg(4, 3, 5), &root).unwrap().set;
    for (rank, world_size) in [(0, 0), (3, 3)] {
        let opts = ReadOptions {
            rank,
            world_size,
            ..ReadOptions::default()
        };
        assert!(matches!(
            set.reader(Split::Train, &opts),
            Err(ShardError::BadReadOptions(_))
        ));
    }
}

#[test]
fn epoch_shuffle_is_deterministic_and_differs_between_epochs() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 8, 6);
    let snap = store.latest_snapshot().unwrap();
    let set = build(&snap, &cfg(4, 4, 0), &dir.path().join("shards")).unwrap().set;
    let epoch = |seed: Option<u64>, prefetch_shards: usize| {
        let opts = ReadOptions {
            epoch_shuffle: seed,
            prefetch_shards,
            ..ReadOptions::default()
        };
        read_all(&set, Split::Train, &opts)
    };
    let stored = epoch(None, 2);
    let e1 = epoch(Some(1), 2);
    assert_eq!(e1, epoch(Some(1), 0), "the same epoch seed gives the same order");
    let e2 = epoch(Some(2), 3);
    assert_ne!(ids(&e1), ids(&e2));
    assert_ne!(ids(&e1), ids(&stored));
    let mut a = e1.clone();
    let mut b = stored.clone();
    a.sort_by(|x, y| x.transition_id.cmp(&y.transition_id));
    b.sort_by(|x, y| x.transition_id.cmp(&y.transition_id));
    assert_eq!(a, b, "an epoch shuffle yields the same samples");

    // With one shard per split only the order within the shard can change: it must.
    let one = build(&snap, &cfg(4, 1000, 0), &dir.path().join("shards")).unwrap().set;
    assert_eq!(one.manifest().train.shards.len(), 1);
    let read = |seed| {
        let opts = ReadOptions {
            epoch_shuffle: seed,
            ..ReadOptions::default()
        };
        ids(&read_all(&one, Split::Train, &opts))
    };
    assert_ne!(
        read(Some(1)),
        read(None),
        "the samples within a shard were not permuted"
    );
    assert_eq!(read(Some(1)), read(Some(1)));
}

#[test]
fn dropping_a_reader_mid_stream_stops_it() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 8, 6);
    let snap = store.latest_snapshot().unwrap();
    let set = build(&snap, &cfg(4, 2, 0), &dir.path().join("shards")).unwrap().set;
    for prefetch_shards in [0, 1, 4] {
        let opts = ReadOptions {
            prefetch_shards,
            ..ReadOptions::default()
        };
        let mut r = set.reader(Split::Train, &opts).unwrap();
        assert!(r.next().unwrap().is_ok());
        drop(r); // must return: the prefetch thread is blocked on a full channel
    }
}

#[test]
fn a_corrupted_shard_file_is_an_error_naming_the_file_and_a_rebuild_repairs_it() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = make_store(&dir.path().join("store"), 6, 6);
    let snap = store.latest_snapshot().unwrap();
    let root = dir.path().join("shards");
    let c = cfg(4, 4, 0);
    let set = build(&snap, &c, &root).unwrap().set;
    let path = set.dir().join("train-00001.bin");
    let good = std::fs::read(&path).unwrap();
    let mut bad = good.clone();
    let n = bad.len();
    bad[n - 10] ^= 0x55;
    std::fs::write(&path, &bad).unwrap();

    let results: Vec<_> = set.reader(Split::Train, &ReadOptions::default()).unwrap().collect();
    let err = results.iter().find_map(|r| r.as_ref().err()).expect("an error");
    assert!(matches!(err, ShardError::CorruptShard { .. }), "{err}");
    assert!(err.to_string().contains("train-00001.bin"), "{err}");
    assert!(results.last().unwrap().is_err(), "the reader stops at the error");
    assert_eq!(
        results.iter().filter(|r| r.is_ok()).count(),
        4,
        "shard 0 was read before"
    );

    // A truncated file is refused when the set is opened.
    std::fs::write(&path, &good[..n - 1]).unwrap();
    let err = ShardSet::open(set.dir()).unwrap_err();
    assert!(err.to_string().contains("train-00001.bin"), "{err}");

    // Building again notices the damage and rebuilds the set whole.
    std::fs::write(&path, &bad).unwrap();
    let again = build(&snap, &c, &root).unwrap();
    assert!(again.created, "a corrupt set is not a valid existing set");
    assert_eq!(std::fs::read(&path).unwrap(), good);
}

#[test]
fn undecodable_and_missing_frames_are_listed_as_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::init(dir.path().join("store").to_str().unwrap()).unwrap();
    let solid = |c: [u8; 3]| (0..W * H).flat_map(|_| c).collect::<Vec<u8>>();
    let frames = vec![
        frame("ok-a", "e", "rgb8", W, H, solid([10, 20, 30])),
        frame("ok-b", "e", "png", W, H, png_bytes(&solid([1, 2, 3]), W, H)),
        frame("garbage", "e", "png", W, H, b"definitely not a png".to_vec()),
        frame("short", "e", "rgb8", W, H, vec![0; 5]),
        frame("jpeg", "e", "jpeg", 8, 8, JPEG.to_vec()),
    ];
    let t = |id: &str, b: &str, a: &str, k| transition(id, "e", Split::Train, Source::Random, b, a, k);
    let mut backwards = t("t-theta", "ok-a", "ok-b", 5);
    backwards.theta_rad = -1.0;
    // An f32 pick a rounding past the image's far edge is brought back inside, not skipped.
    let mut edge = t("t-edge", "ok-a", "ok-b", 6);
    edge.pick_px_x = W as f32;
    let transitions = vec![
        t("t-good", "ok-a", "ok-b", 0),
        t("t-garbage", "ok-a", "garbage", 1),
        t("t-short", "short", "ok-b", 2),
        t("t-missing", "ok-b", "nowhere", 3),
        t("t-jpeg", "jpeg", "ok-a", 4),
        backwards,
        edge,
    ];
    write(&store, &frames, &transitions);
    let snap = store.latest_snapshot().unwrap();
    let set = build(&snap, &cfg(4, 8, 0), &dir.path().join("shards")).unwrap().set;
    let skipped: BTreeMap<&str, &str> = set
        .manifest()
        .skipped
        .iter()
        .map(|s| (s.transition_id.as_str(), s.reason.as_str()))
        .collect();
    assert_eq!(skipped.len(), 4, "{skipped:?}");
    assert!(skipped["t-garbage"].contains("after frame garbage"), "{skipped:?}");
    assert!(
        skipped["t-theta"].contains("action out of range") && skipped["t-theta"].contains("-1"),
        "{skipped:?}"
    );
    assert!(skipped["t-short"].contains("before frame short"), "{skipped:?}");
    assert!(
        skipped["t-missing"].contains("after frame nowhere is not in snapshot"),
        "{skipped:?}"
    );
    let samples = read_all(&set, Split::Train, &ReadOptions::default());
    let by_id: HashMap<&str, &Sample> = samples.iter().map(|s| (s.transition_id.as_str(), s)).collect();
    assert_eq!(by_id.len(), 3);
    assert!(by_id["t-edge"].offsets.pick_dx <= 0.5);
    assert_eq!(by_id["t-good"].before, solid([10, 20, 30])[..48].to_vec());
    assert_eq!(by_id["t-good"].after, solid([1, 2, 3])[..48].to_vec());
    // The JPEG frame (a solid rgb(200, 40, 90) at quality 100) decodes close to its colour.
    for px in by_id["t-jpeg"].before.chunks(3) {
        for (got, want) in px.iter().zip([200u8, 40, 90]) {
            assert!(got.abs_diff(want) <= 3, "jpeg pixel {px:?}");
        }
    }
    assert_eq!(set.manifest().filtered.kept, 7);
}

#[test]
fn random_subsets_are_nested_and_validation_sources_fix_the_validation_set() {
    let dir = tempfile::tempdir().unwrap();
    let (store, fx) = make_store(&dir.path().join("store"), 12, 4);
    let snap = store.latest_snapshot().unwrap();
    let shards = dir.path().join("shards");
    // In the fixture every random episode is a training episode and every active one validation.
    let random_total = fx.transitions.iter().filter(|t| t.source == "random").count();
    let active_total = fx.transitions.iter().filter(|t| t.source == "active").count();
    assert!(random_total > 12 && active_total > 0);
    let subset = |n: Option<u64>| {
        let c = ShardConfig {
            random_subset: n,
            ..cfg(4, 4, 0)
        };
        let set = build(&snap, &c, &shards).unwrap().set;
        let train: BTreeSet<String> = ids(&read_all(&set, Split::Train, &ReadOptions::default()))
            .into_iter()
            .collect();
        let val: BTreeSet<String> = ids(&read_all(&set, Split::Val, &ReadOptions::default()))
            .into_iter()
            .collect();
        (train, val, set.manifest().filtered.clone())
    };
    let (small, val_small, counts) = subset(Some(5));
    let (large, val_large, _) = subset(Some(12));
    let (all, val_all, _) = subset(None);
    assert_eq!(small.len(), 5);
    assert_eq!(large.len(), 12);
    assert_eq!(all.len(), random_total);
    assert!(small.is_subset(&large) && large.is_subset(&all), "subsets must nest");
    assert_eq!(counts.outside_subset as usize, random_total - 5);
    assert_eq!(val_small, val_large, "the validation set does not depend on the subset");
    assert_eq!(val_small, val_all);
    assert_eq!(val_all.len(), active_total);

    // Validating on random data only drops the active validation episodes.
    let fixed = ShardConfig {
        sources: vec![Source::Random, Source::Active],
        val_sources: Some(vec![Source::Random]),
        ..cfg(4, 4, 0)
    };
    let set = build(&snap, &fixed, &shards).unwrap().set;
    assert_eq!(set.samples(Split::Val), 0);
    assert_eq!(set.samples(Split::Train) as usize, random_total);
    let f = &set.manifest().filtered;
    assert_eq!(f.not_validated as usize, active_total);
    assert_eq!(f.kept, set.samples(Split::Train) + set.samples(Split::Val));

    // The new keys are absent from a default config, so the ids of existing sets hold.
    let plain = serde_json::to_value(cfg(4, 4, 0)).unwrap();
    assert!(plain.get("random_subset").is_none() && plain.get("val_sources").is_none());
    let bad = ShardConfig {
        sources: vec![Source::Random],
        val_sources: Some(vec![Source::Demo]),
        ..cfg(4, 4, 0)
    };
    assert!(matches!(build(&snap, &bad, &shards), Err(ShardError::BadConfig(_))));
}

#[test]
fn a_format_1_shard_file_is_refused_with_what_to_do() {
    let mut old = b"RLSHARD1".to_vec();
    old.extend_from_slice(&2u64.to_le_bytes());
    old.extend_from_slice(b"{}");
    let err = ropeline_shard::parse_shard_bytes(Path::new("old/train-00000.bin"), &old, 4).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("old/train-00000.bin"), "{msg}");
    assert!(
        msg.contains("format 1") && msg.contains("build the shard set again"),
        "{msg}"
    );

    // An offset outside its bin is a corrupt record, named.
    let header = ropeline_shard::ShardHeader {
        format_version: ropeline_shard::FORMAT_VERSION,
        set_id: "0123456789abcdef".into(),
        split: Split::Train,
        index: 0,
        input_size: 4,
        transition_ids: vec!["t0".into()],
    };
    let json = serde_json::to_vec(&header).unwrap();
    let mut file = ropeline_shard::MAGIC.to_vec();
    file.extend_from_slice(&(json.len() as u64).to_le_bytes());
    file.extend_from_slice(&json);
    file.extend(std::iter::repeat_n(0u8, ropeline_shard::record_bytes(4) - 4));
    file.extend_from_slice(&0.75f32.to_le_bytes());
    let err = ropeline_shard::parse_shard_bytes(Path::new("x.bin"), &file, 4).unwrap_err();
    assert!(
        err.to_string().contains("record 0 (t0)") && err.to_string().contains("0.75"),
        "{err}"
    );
}

#[test]
fn a_workspace_grid_covers_the_picks_and_centres_a_row_on_the_reset_rope() {
    let dir = tempfile::tempdir().unwrap();
    // Picks spread over x in [10 %, 80 %) and y in [20 %, 80 %) of the image; every episode's
    // first pick on the reset rope at y = 52 %; one training pick far out in a corner.
    let golden = |k: u32, a: f64| (f64::from(k) * a).fract();
    let pick = |e: u32, s: u32| {
        let k = e * 8 + s;
        let (fx, fy) = match (e, s) {
            (0, 3) => (0.99, 0.01),
            (_, 0) => (0.1 + 0.7 * golden(k, 0.618_034), 0.52),
            _ => (0.1 + 0.7 * golden(k, 0.618_034), 0.2 + 0.6 * golden(k, 0.754_878)),
        };
        ((fx * f64::from(W)) as f32, (fy * f64::from(H)) as f32)
    };
    let (store, fx) = make_store_with_picks(&dir.path().join("store"), 48, 8, &pick);
    let snap = store.latest_snapshot().unwrap();
    let shards = dir.path().join("shards");
    let workspace = ShardConfig {
        pick_grid: PickGrid::Workspace,
        ..cfg(4, 16, 0)
    };
    let set = build(&snap, &workspace, &shards).unwrap().set;
    let region = set.manifest().pick_region;
    let [x0, y0, x1, y1] = region.to_array();
    let cell_y = (y1 - y0) / 20.0;
    assert!((x0 - 0.1).abs() < 0.02, "x range {x0}..{x1}");
    assert!(
        (x1 - 0.8).abs() < 0.02,
        "x range {x0}..{x1}: the corner pick is in the cut tail"
    );
    assert!((y1 - y0 - 0.6).abs() < 0.02, "y range {y0}..{y1}");
    assert!(
        (y0 - 0.2).abs() <= cell_y / 2.0 + 0.02,
        "rows shifted by more than half a cell: {y0}"
    );
    let reset_row = (f64::from(pick(0, 0).1) / f64::from(H) - y0) / cell_y;
    assert!(
        (reset_row.fract() - 0.5).abs() < 1e-6,
        "reset rope at row position {reset_row}"
    );

    // Every sample's pick is relabelled on the workspace grid; θ and length keep the table's bins.
    let grid = ActionGrid::new(ImageSize::new(W, H)).with_region(region);
    let by_id: HashMap<&str, &TransitionRow> = fx.transitions.iter().map(|t| (t.transition_id.as_str(), t)).collect();
    let mut samples = read_all(&set, Split::Train, &ReadOptions::default());
    samples.extend(read_all(&set, Split::Val, &ReadOptions::default()));
    assert!(samples.len() > 200);
    for sm in &samples {
        let t = by_id[sm.transition_id.as_str()];
        let image = ImageSize::new(t.image_width, t.image_height);
        let action = Action::new(
            image,
            PixelPoint::new(f64::from(t.pick_px_x), f64::from(t.pick_px_y)),
            t.theta_rad,
            t.length_m,
        )
        .unwrap();
        let want = DiscreteAction {
            pick: grid.pick_class(action.pick()).unwrap(),
            ..label_of(t)
        };
        assert_eq!(sm.label, want, "{}", sm.transition_id);
        assert_eq!(sm.offsets, grid.offsets(&action, &want), "{}", sm.transition_id);
    }
    // The corner pick lies outside the workspace and goes to its corner cell.
    let corner = samples.iter().find(|sm| sm.transition_id == "ep000-t003").unwrap();
    assert_eq!((corner.label.pick.row(), corner.label.pick.col()), (0, 19));

    // The image grid is another set, with the table's labels and the whole image as its region.
    let image = build(&snap, &cfg(4, 16, 0), &shards).unwrap().set;
    assert_ne!(image.id(), set.id());
    assert!(image.manifest().pick_region.is_whole_image());
    for sm in read_all(&image, Split::Train, &ReadOptions::default()) {
        assert_eq!(sm.label, label_of(by_id[sm.transition_id.as_str()]));
    }
    assert!(serde_json::to_value(cfg(4, 16, 0)).unwrap().get("pick_grid").is_none());
    assert_eq!(region, PickRegion::try_from(region.to_array()).unwrap());

    // Too few picks to place a workspace is an error that says what to do.
    let (small, _) = make_store_with_picks(&dir.path().join("small"), 4, 4, &pick);
    let err = build(&small.latest_snapshot().unwrap(), &workspace, &dir.path().join("s2")).unwrap_err();
    assert!(
        matches!(&err, ShardError::BadConfig(m) if m.contains("pick_grid = \"image\"")),
        "{err}"
    );
}
