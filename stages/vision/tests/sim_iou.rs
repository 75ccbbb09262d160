//! The colour segmentation against the simulator's ground-truth rope footprint, for every rope and
//! table preset, on the initial rope and after random on-rope actions (crossings, shading, the
//! clamp): every frame of a short walk held to a floor, and the mean over a few hundred frames
//! measured, reported and held to its own floors.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::{Action, PixelPoint};
use ropeline_sim::{RopePreset, RopeWorld, SimConfig, TablePreset};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

fn presets() -> Vec<(RopePreset, RopeColour, TablePreset, TableColour)> {
    let mut v = Vec::new();
    for (rp, rc) in [
        (RopePreset::Red, RopeColour::Red),
        (RopePreset::WhiteJute, RopeColour::WhiteJute),
        (RopePreset::BlackCotton, RopeColour::BlackCotton),
    ] {
        for (tp, tc) in [
            (TablePreset::Green, TableColour::Green),
            (TablePreset::White, TableColour::White),
        ] {
            v.push((rp, rc, tp, tc));
        }
    }
    v
}

/// A walk of `frames` frames: the IoU of each, then a random action picking on the rope (drag
/// length from `min_length_m` to 15 cm) so the next frame shows it moved.
fn iou_walk(
    (rope_preset, rope, table_preset, table): (RopePreset, RopeColour, TablePreset, TableColour),
    world_seed: u64,
    action_seed: u64,
    frames: usize,
    min_length_m: f64,
) -> Vec<f64> {
    let mut world = RopeWorld::new(SimConfig::preset(rope_preset, table_preset), world_seed).unwrap();
    let config = SegmentConfig::for_presets(rope, table);
    let mut rng = ChaCha8Rng::seed_from_u64(action_seed);
    let mut ious = Vec::with_capacity(frames);
    for _ in 0..frames {
        let frame = world.render();
        ious.push(segment(&frame.rgb, frame.size, &config).unwrap().iou(&frame.rope_mask));
        let rope_pixels: Vec<usize> = (0..frame.rope_mask.len()).filter(|&i| frame.rope_mask[i]).collect();
        if rope_pixels.is_empty() {
            continue;
        }
        let i = rope_pixels[rng.random_range(0..rope_pixels.len())];
        let w = frame.size.width as usize;
        let pick = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let theta = rng.random_range(0.0..std::f64::consts::TAU);
        let action = Action::new(frame.size, pick, theta, rng.random_range(min_length_m..0.15)).unwrap();
        let _ = world.execute(&action);
    }
    ious
}

#[test]
fn segmentation_matches_the_rendered_rope_mask() {
    const MIN_IOU: f64 = 0.8;
    for preset in presets() {
        let (_, rope, _, table) = preset;
        let ious = iou_walk(preset, 3, 9, 6, 0.02);
        for (step, iou) in ious.iter().enumerate() {
            assert!(
                *iou >= MIN_IOU,
                "{rope:?} on {table:?}, frame {step}: IoU {iou:.3} < {MIN_IOU}"
            );
        }
        println!(
            "{rope:?} on {table:?}: worst IoU {:.3}",
            ious.iter().copied().fold(1.0, f64::min)
        );
    }
}

#[test]
fn mean_iou_over_hundreds_of_frames_holds_its_floor() {
    const FRAMES_PER_PRESET: usize = 50;
    const MIN_MEAN_IOU: f64 = 0.9;
    const MIN_FRAME_IOU: f64 = 0.75;
    let mut all = Vec::new();
    for preset in presets() {
        let (_, rope, _, table) = preset;
        let ious = iou_walk(preset, 11, 5, FRAMES_PER_PRESET, 0.01);
        let mean = ious.iter().sum::<f64>() / ious.len() as f64;
        println!("{rope:?} on {table:?}: mean IoU {mean:.3} over {FRAMES_PER_PRESET} frames");
        all.extend(ious);
    }
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let worst = all.iter().copied().fold(1.0, f64::min);
    println!(
        "all presets: mean IoU {mean:.3} over {} frames, worst frame {worst:.3}",
        all.len()
    );
    assert!(mean >= MIN_MEAN_IOU, "mean IoU {mean:.3} < {MIN_MEAN_IOU}");
    assert!(worst >= MIN_FRAME_IOU, "worst frame IoU {worst:.3} < {MIN_FRAME_IOU}");
}
