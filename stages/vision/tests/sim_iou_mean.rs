//! The segmentation's IoU against the simulator's ground-truth rope footprint, measured on a few
//! hundred frames (every rope and table preset, 50 frames each, after random on-rope actions), with
//! the mean and the worst frame reported and held to floors.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::{Action, PixelPoint};
use ropeline_sim::{RopePreset, RopeWorld, SimConfig, TablePreset};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

const FRAMES_PER_PRESET: usize = 50;
/// The mean over all frames must clear this.
const MIN_MEAN_IOU: f64 = 0.9;
/// And every single frame this.
const MIN_FRAME_IOU: f64 = 0.75;

#[test]
fn mean_iou_over_hundreds_of_frames_holds_its_floor() {
    let presets = [
        (RopePreset::Red, RopeColour::Red, TablePreset::Green, TableColour::Green),
        (RopePreset::Red, RopeColour::Red, TablePreset::White, TableColour::White),
        (
            RopePreset::WhiteJute,
            RopeColour::WhiteJute,
            TablePreset::Green,
            TableColour::Green,
        ),
        (
            RopePreset::WhiteJute,
            RopeColour::WhiteJute,
            TablePreset::White,
            TableColour::White,
        ),
        (
            RopePreset::BlackCotton,
            RopeColour::BlackCotton,
            TablePreset::Green,
            TableColour::Green,
        ),
        (
            RopePreset::BlackCotton,
            RopeColour::BlackCotton,
            TablePreset::White,
            TableColour::White,
        ),
    ];
    let (mut sum, mut n, mut worst) = (0.0f64, 0usize, 1.0f64);
    for (rp, rc, tp, tc) in presets {
        let mut world = RopeWorld::new(SimConfig::preset(rp, tp), 11).unwrap();
        let config = SegmentConfig::for_presets(rc, tc);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut preset_sum = 0.0;
        for _ in 0..FRAMES_PER_PRESET {
            let frame = world.render();
            let iou = segment(&frame.rgb, frame.size, &config).unwrap().iou(&frame.rope_mask);
            preset_sum += iou;
            worst = worst.min(iou);
            let rope: Vec<usize> = (0..frame.rope_mask.len()).filter(|&i| frame.rope_mask[i]).collect();
            if rope.is_empty() {
                continue;
            }
            let i = rope[rng.random_range(0..rope.len())];
            let w = frame.size.width as usize;
            let pick = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let action = Action::new(
                frame.size,
                pick,
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.01..0.15),
            )
            .unwrap();
            let _ = world.execute(&action);
        }
        println!(
            "{rc:?} on {tc:?}: mean IoU {:.3} over {FRAMES_PER_PRESET} frames",
            preset_sum / FRAMES_PER_PRESET as f64
        );
        sum += preset_sum;
        n += FRAMES_PER_PRESET;
    }
    let mean = sum / n as f64;
    println!("all presets: mean IoU {mean:.3} over {n} frames, worst frame {worst:.3}");
    assert!(mean >= MIN_MEAN_IOU, "mean IoU {mean:.3} < {MIN_MEAN_IOU}");
    assert!(worst >= MIN_FRAME_IOU, "worst frame IoU {worst:.3} < {MIN_FRAME_IOU}");
}
