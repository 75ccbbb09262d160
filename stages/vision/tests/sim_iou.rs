//! The colour segmentation against the simulator's ground-truth rope mask, for every rope and
//! table preset, on the initial rope and after random actions (crossings, shading, the clamp).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::{Action, PixelPoint};
use ropeline_sim::{RopePreset, RopeWorld, SimConfig, TablePreset};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

/// The floor every frame must clear.
const MIN_IOU: f64 = 0.8;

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

#[test]
fn segmentation_matches_the_rendered_rope_mask() {
    for (rope_preset, rope, table_preset, table) in presets() {
        let mut world = RopeWorld::new(SimConfig::preset(rope_preset, table_preset), 3).unwrap();
        let config = SegmentConfig::for_presets(rope, table);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut worst = 1.0f64;
        for step in 0..6 {
            let frame = world.render();
            let mask = segment(&frame.rgb, frame.size, &config).unwrap();
            let iou = mask.iou(&frame.rope_mask);
            worst = worst.min(iou);
            assert!(
                iou >= MIN_IOU,
                "{rope:?} on {table:?}, frame {step}: IoU {iou:.3} < {MIN_IOU}"
            );
            // Pick on the rope, so the next frame shows it moved.
            let rope_pixels: Vec<usize> = (0..frame.rope_mask.len()).filter(|&i| frame.rope_mask[i]).collect();
            let i = rope_pixels[rng.random_range(0..rope_pixels.len())];
            let w = frame.size.width as usize;
            let pick = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let action = Action::new(
                frame.size,
                pick,
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.02..0.15),
            )
            .unwrap();
            let _ = world.execute(&action);
        }
        println!("{rope:?} on {table:?}: worst IoU {worst:.3}");
    }
}
