//! Synthetic episodes with the shapes and sizes of real ones, for trying the store and for its
//! benchmark before any robot has run. Deterministic: the same seed gives the same bytes.

use std::collections::BTreeMap;

use ropeline_schemas::Table;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_schemas::tables::THUMBNAIL_BYTES;
use ropeline_schemas::{Action, ActionGrid, CameraCalibration, ImageSize, PixelPoint, Split};

/// What to generate.
#[derive(Debug, Clone, Copy)]
pub struct SynthSpec {
    pub seed: u64,
    pub episodes: u32,
    pub steps: u32,
    pub image: ImageSize,
    pub round: u32,
}

/// The rows of all three tables.
#[derive(Debug, Default)]
pub struct SynthRows {
    pub episodes: Vec<EpisodeRow>,
    pub transitions: Vec<TransitionRow>,
    pub frames: Vec<FrameRow>,
}

/// A small xorshift generator: no dependency, stable output across releases.
struct XorShift(u64);

impl XorShift {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

pub fn generate(spec: SynthSpec) -> SynthRows {
    let mut rng = XorShift(spec.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let hash = format!("{:016x}", spec.seed).repeat(4);
    let calibration = CameraCalibration::top_down(spec.image, 0.9).ok();
    let calibration_json = calibration
        .as_ref()
        .and_then(|c| serde_json::to_string(c).ok())
        .unwrap_or_default();
    let grid = ActionGrid::new(spec.image);
    let mut out = SynthRows::default();
    for e in 0..spec.episodes {
        let episode_id = format!("{}-e{e:05}", &hash[..16]);
        let split = Split::for_episode(&episode_id, ropeline_schemas::tables::DEFAULT_VAL_PER_MILLE).as_str();
        let t0 = 1_700_000_000_000_000_000 + i64::from(e) * 2_000_000_000_000;
        for f in 0..=spec.steps {
            out.frames.push(frame(&mut rng, spec, &hash, &episode_id, e, f, t0));
        }
        for s in 0..spec.steps {
            if let Some(t) = transition(
                &mut rng,
                spec,
                &grid,
                calibration.as_ref(),
                &hash,
                &episode_id,
                split,
                e,
                s,
                t0,
            ) {
                out.transitions.push(t);
            }
        }
        out.episodes.push(EpisodeRow {
            episode_id,
            round: spec.round,
            source: "random".into(),
            split: split.into(),
            source_file_hash: hash.clone(),
            source_file_name: format!("synthetic-{}.mcap", spec.seed),
            episode_index: e,
            started_at_ns: t0,
            ended_at_ns: t0 + i64::from(spec.steps) * 30_000_000_000,
            transition_count: spec.steps,
            frames_not_copied: u64::from(spec.steps) * 28,
            ended_by: "reset".into(),
            robot: "synthetic".into(),
            rope_preset: Some("red".into()),
            table_preset: Some("green".into()),
            seed: Some(spec.seed),
            calibration_json: calibration_json.clone(),
            flagged_transitions: 0,
        });
    }
    out
}

fn frame_id(hash: &str, episode: u32, index: u32) -> String {
    format!("{}-f{}", &hash[..16], episode * 100_000 + index)
}

fn frame(rng: &mut XorShift, spec: SynthSpec, hash: &str, episode_id: &str, e: u32, f: u32, t0: i64) -> FrameRow {
    let pixels = spec.image.pixel_count() as usize;
    let base = (rng.next() & 0xff) as u8;
    // Mostly-flat images with some noise, compressible like a real table with a rope on it.
    let image: Vec<u8> = (0..pixels * 3)
        .map(|i| if i % 97 == 0 { rng.next() as u8 } else { base })
        .collect();
    let mask: Vec<u8> = (0..pixels.div_ceil(8))
        .map(|i| if i % 31 == 0 { 0xff } else { 0 })
        .collect();
    let points_px: Vec<f32> = (0..256)
        .map(|_| (rng.unit() * f64::from(spec.image.width)) as f32)
        .collect();
    FrameRow {
        frame_id: frame_id(hash, e, f),
        episode_id: episode_id.into(),
        round: spec.round,
        captured_at_ns: t0 + i64::from(f) * 30_000_000_000,
        width: spec.image.width,
        height: spec.image.height,
        encoding: "rgb8".into(),
        image,
        depth_encoding: None,
        depth: None,
        rope_pixel_count: (pixels / 31) as u32,
        mask,
        points_px,
        thumbnail: (0..THUMBNAIL_BYTES).map(|i| base.wrapping_add(i as u8)).collect(),
        source_file_hash: hash.into(),
        log_offset: u64::from(f) * 1_000_000,
    }
}

#[allow(clippy::too_many_arguments)]
fn transition(
    rng: &mut XorShift,
    spec: SynthSpec,
    grid: &ActionGrid,
    calibration: Option<&CameraCalibration>,
    hash: &str,
    episode_id: &str,
    split: &str,
    e: u32,
    s: u32,
    t0: i64,
) -> Option<TransitionRow> {
    let (w, h) = (f64::from(spec.image.width), f64::from(spec.image.height));
    let pick = PixelPoint::new(rng.unit() * w, rng.unit() * h);
    let theta = Action::wrap_theta(rng.unit() * std::f64::consts::TAU);
    let length = 0.01 + rng.unit() * 0.14;
    let action = Action::new(spec.image, pick, theta, length).ok()?;
    let labels = grid.encode(&action).ok()?;
    let cal = calibration?;
    let pick_m = cal.to_table(pick);
    let drop_px = cal.to_pixel(pick_m.displaced(theta, length));
    Some(TransitionRow {
        transition_id: format!("{episode_id}-t{s:05}"),
        episode_id: episode_id.into(),
        round: spec.round,
        step: s,
        action_id: u64::from(e) * 1000 + u64::from(s),
        source: "random".into(),
        split: split.into(),
        before_frame_id: frame_id(hash, e, s),
        after_frame_id: frame_id(hash, e, s + 1),
        image_width: spec.image.width,
        image_height: spec.image.height,
        pick_px_x: pick.x as f32,
        pick_px_y: pick.y as f32,
        drop_px_x: drop_px.x as f32,
        drop_px_y: drop_px.y as f32,
        pick_m_x: pick_m.x,
        pick_m_y: pick_m.y,
        theta_rad: theta,
        length_m: length,
        pick_class: labels.pick.index() as u16,
        theta_bin: labels.theta.index() as u8,
        length_bin: labels.length.index() as u8,
        started_at_ns: t0 + i64::from(s) * 30_000_000_000,
        settled_at_ns: t0 + i64::from(s + 1) * 30_000_000_000 - 1,
        source_file_hash: hash.into(),
        request_log_offset: u64::from(s) * 1_000_000,
        result_log_offset: u64::from(s) * 1_000_000 + 10,
        rope_displacement_px: rng.unit() as f32 * 10.0,
        pick_missed_rope: false,
        barely_moved: false,
        rope_left_workspace: false,
        frozen_frame: false,
        slipped: false,
    })
}

/// Writes the rows of all three tables as one snapshot, one file per table.
pub fn write_rows(
    store: &ropeline_store::Store,
    round: u32,
    rows: &SynthRows,
    operation: &str,
    retries: u32,
) -> anyhow::Result<ropeline_store::SnapshotId> {
    let mut txn = store.begin(operation)?;
    let bar = crate::progress::bar(3, "writing tables");
    txn.write(
        Table::Episodes,
        round,
        &[EpisodeRow::to_batch(&rows.episodes)?],
        BTreeMap::new(),
    )?;
    bar.inc(1);
    txn.write(
        Table::Transitions,
        round,
        &[TransitionRow::to_batch(&rows.transitions)?],
        BTreeMap::new(),
    )?;
    bar.inc(1);
    // Frames in batches, so one batch never holds more than a few hundred images.
    let batches = rows
        .frames
        .chunks(256)
        .map(FrameRow::to_batch)
        .collect::<Result<Vec<_>, _>>()?;
    txn.write(Table::Frames, round, &batches, BTreeMap::new())?;
    bar.finish_and_clear();
    Ok(txn.commit_with_retries(retries)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synthetic_rows_are_consistent_and_deterministic() {
        let spec = SynthSpec {
            seed: 3,
            episodes: 2,
            steps: 4,
            image: ImageSize::new(48, 48),
            round: 0,
        };
        let a = generate(spec);
        let b = generate(spec);
        assert_eq!(a.transitions, b.transitions);
        assert_eq!(a.frames, b.frames);
        assert_eq!(a.episodes.len(), 2);
        assert_eq!(a.transitions.len(), 8);
        assert_eq!(a.frames.len(), 10);
        for t in &a.transitions {
            assert!(a.frames.iter().any(|f| f.frame_id == t.before_frame_id));
            assert!(a.frames.iter().any(|f| f.frame_id == t.after_frame_id));
        }
    }
}
