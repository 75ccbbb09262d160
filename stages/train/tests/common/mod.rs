//! A synthetic task the inverse model must solve: a red square on a green table moves by a known
//! displacement between the before and after image. The pick is the square's cell, the direction
//! and length those of the move. Written as a real store, then sharded the way `ropeline shard` does.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::f64::consts::TAU;
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::action::{LENGTH_BINS, PICK_GRID, THETA_BINS};
use ropeline_schemas::rows::{FrameRow, TransitionRow};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{ActionGrid, ImageSize, PixelPoint, Table};
use ropeline_shard::{ShardConfig, ShardSet};
use ropeline_store::Store;
use ropeline_train::model::{ConvSpec, ModelConfig};

pub const SIDE: u32 = 64;
const SQUARE: i64 = 6;
/// Pixels per metre of the synthetic camera: a 15 cm move spans about 60 % of the image.
const PX_PER_M: f64 = 250.0;

/// A network small enough to train in seconds on 32×32 inputs.
pub fn tiny_model() -> ModelConfig {
    let c = ConvSpec::new;
    ModelConfig {
        name: "tiny".into(),
        input_size: 32,
        convs: vec![c(16, 5, 2, 2), c(32, 3, 2, 1)],
        feature_dim: 64,
        hidden_dim: 64,
        bin_offsets: false,
        pick_region: ropeline_schemas::PickRegion::WHOLE_IMAGE,
    }
}

/// The synthetic task's actions off their bins' centres, by a rule of the class: the pick ±0.35
/// of a cell by the parity of its column (x) and row (y), θ +0.3 of a bin for the directions 0
/// and 18 and -0.3 for 9 and 27, the length +0.4 of a bin in bin 2 and -0.4 in bin 7.
pub fn class_rule_offsets(row: u32, col: u32, theta_bin: u32, length_bin: u32) -> [f64; 4] {
    let parity = |v: u32| if v.is_multiple_of(2) { 0.35 } else { -0.35 };
    let theta = if theta_bin.is_multiple_of(18) { 0.3 } else { -0.3 };
    let length = if length_bin == 2 { 0.4 } else { -0.4 };
    [parity(col), parity(row), theta, length]
}

fn draw(center: (f64, f64)) -> Vec<u8> {
    let mut img = vec![0u8; (SIDE * SIDE * 3) as usize];
    for px in img.chunks_exact_mut(3) {
        px.copy_from_slice(&[40, 140, 60]);
    }
    let (cx, cy) = (center.0.round() as i64, center.1.round() as i64);
    for y in (cy - SQUARE / 2)..(cy + SQUARE / 2) {
        for x in (cx - SQUARE / 2)..(cx + SQUARE / 2) {
            if (0..SIDE as i64).contains(&x) && (0..SIDE as i64).contains(&y) {
                let i = ((y * SIDE as i64 + x) * 3) as usize;
                img[i..i + 3].copy_from_slice(&[200, 30, 30]);
            }
        }
    }
    img
}

/// Writes `n` transitions (every 10th episode of 5 transitions in validation) into a new store.
pub fn synthetic_store(root: &Path, n: usize, seed: u64) -> Store {
    synthetic_store_with(root, n, seed, false)
}

/// [`synthetic_store`], with every action at the centres of its bins or, with `off_centre`, at
/// [`class_rule_offsets`] inside them.
pub fn synthetic_store_with(root: &Path, n: usize, seed: u64, off_centre: bool) -> Store {
    let store = Store::init(root.to_str().unwrap()).unwrap();
    let grid = ActionGrid::new(ImageSize::new(SIDE, SIDE));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut transitions, mut frames) = (Vec::new(), Vec::new());
    let cell = f64::from(SIDE) / f64::from(PICK_GRID);
    for i in 0..n {
        let episode = i / 5;
        let split = if episode % 10 == 9 { "val" } else { "train" };
        // Picks on a 5×5 subset of cells, four directions, two lengths: learnable in seconds.
        let (row, col) = (4 + 3 * rng.random_range(0..5u32), 4 + 3 * rng.random_range(0..5u32));
        let theta_bin = 9 * rng.random_range(0..4u32);
        let length_bin = [2u32, 7][rng.random_range(0..2usize)];
        let [dx, dy, dt, dl] = if off_centre {
            class_rule_offsets(row, col, theta_bin, length_bin)
        } else {
            [0.0; 4]
        };
        let pick = PixelPoint::new((f64::from(col) + 0.5 + dx) * cell, (f64::from(row) + 0.5 + dy) * cell);
        let theta = (f64::from(theta_bin) + 0.5 + dt) * TAU / f64::from(THETA_BINS);
        let length = 0.01 + (f64::from(length_bin) + 0.5 + dl) * 0.14 / f64::from(LENGTH_BINS);
        // Table +y is image up, so the image's y grows against sin θ.
        let drop = (
            pick.x + length * PX_PER_M * theta.cos(),
            pick.y - length * PX_PER_M * theta.sin(),
        );
        let action = ropeline_schemas::Action::new(grid.image(), pick, theta, length).unwrap();
        let d = grid.encode(&action).unwrap();
        let (before_id, after_id) = (format!("syn-f{i}-a"), format!("syn-f{i}-b"));
        for (id, img) in [(&before_id, draw((pick.x, pick.y))), (&after_id, draw(drop))] {
            frames.push(FrameRow {
                frame_id: id.clone(),
                episode_id: format!("syn-e{episode}"),
                round: 0,
                captured_at_ns: i as i64,
                width: SIDE,
                height: SIDE,
                encoding: "rgb8".into(),
                image: img,
                depth_encoding: None,
                depth: None,
                rope_pixel_count: 36,
                mask: Vec::new(),
                points_px: Vec::new(),
                thumbnail: vec![0; THUMBNAIL_BYTES],
                source_file_hash: "ab".repeat(32),
                log_offset: i as u64,
            });
        }
        transitions.push(TransitionRow {
            transition_id: format!("syn-t{i:05}"),
            episode_id: format!("syn-e{episode}"),
            round: 0,
            step: (i % 5) as u32,
            action_id: i as u64,
            source: "random".into(),
            split: split.into(),
            before_frame_id: before_id,
            after_frame_id: after_id,
            image_width: SIDE,
            image_height: SIDE,
            pick_px_x: pick.x as f32,
            pick_px_y: pick.y as f32,
            drop_px_x: drop.0 as f32,
            drop_px_y: drop.1 as f32,
            pick_m_x: 0.0,
            pick_m_y: 0.0,
            theta_rad: theta,
            length_m: length,
            pick_class: d.pick.index() as u16,
            theta_bin: d.theta.index() as u8,
            length_bin: d.length.index() as u8,
            started_at_ns: i as i64,
            settled_at_ns: i as i64 + 1,
            source_file_hash: "ab".repeat(32),
            request_log_offset: 0,
            result_log_offset: 0,
            rope_displacement_px: 10.0,
            pick_missed_rope: false,
            barely_moved: false,
            rope_left_workspace: false,
            frozen_frame: false,
            slipped: false,
        });
    }
    let mut txn = store.begin("synthetic").unwrap();
    txn.write(
        Table::Transitions,
        0,
        &[TransitionRow::to_batch(&transitions).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    txn.write(
        Table::Frames,
        0,
        &[FrameRow::to_batch(&frames).unwrap()],
        BTreeMap::new(),
    )
    .unwrap();
    txn.commit().unwrap();
    store
}

/// The synthetic store sharded at the tiny model's input size.
pub fn synthetic_shards(dir: &Path, n: usize, seed: u64) -> ShardSet {
    synthetic_shards_with(dir, n, seed, false)
}

/// [`synthetic_shards`] of [`synthetic_store_with`].
pub fn synthetic_shards_with(dir: &Path, n: usize, seed: u64, off_centre: bool) -> ShardSet {
    synthetic_shards_on(dir, n, seed, off_centre, ropeline_shard::PickGrid::Image)
}

/// [`synthetic_shards_with`], the pick classes cells of `pick_grid`.
pub fn synthetic_shards_on(
    dir: &Path,
    n: usize,
    seed: u64,
    off_centre: bool,
    pick_grid: ropeline_shard::PickGrid,
) -> ShardSet {
    let store = synthetic_store_with(&dir.join("store"), n, seed, off_centre);
    let snap = store.latest_snapshot().unwrap();
    let cfg = ShardConfig {
        input_size: 32,
        samples_per_shard: 64,
        pick_grid,
        ..ShardConfig::default()
    };
    ropeline_shard::build(&snap, &cfg, &dir.join("shards")).unwrap().set
}
