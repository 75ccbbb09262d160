//! How far saved models' decoded actions lie from the recorded ones on a shard set's validation
//! pairs, beside their class accuracy: what decoding at the bins' centres costs, and what bin
//! offsets win back.
//!
//! `cargo run --release -p ropeline-train --example decoded_error -- SHARD_SET_DIR MODEL_DIR...`
//!
//! Pick errors are given in cells of each model's own grid and in pixels of the 240-px camera
//! image, which compares models whose grids differ (the whole image against the workspace).

use std::path::Path;

use ropeline_schemas::policy::Observation;
use ropeline_schemas::{ImageSize, Split};
use ropeline_shard::{ReadOptions, Sample, ShardSet};
use ropeline_train::{AccuracyCounter, DecodedErrorCounter, InverseModel};

/// The camera image the shard set's frames were resized from (the set keeps only the model's
/// input side): the simulator's and the paper's 240 px.
const CAMERA: ImageSize = ImageSize::new(240, 240);

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((set_dir, models)) = args.split_first().filter(|(_, m)| !m.is_empty()) else {
        return Err("usage: decoded_error SHARD_SET_DIR MODEL_DIR...".into());
    };
    let set = ShardSet::open(Path::new(set_dir))?;
    let val: Vec<Sample> = set
        .reader(Split::Val, &ReadOptions::default())?
        .collect::<Result<_, _>>()?;
    let side = set.input_size();
    let size = ImageSize::new(side, side);
    println!(
        "{} validation pairs of {}; errors in bins, and the pick's in pixels of a {CAMERA} camera image",
        val.len(),
        set.id()
    );
    println!(
        "model | cell, px | pick exact / ±1 | pick error mean / median, cells | pick error mean / median, px | θ error, bins | length error, bins"
    );
    for dir in models {
        let model = InverseModel::load(Path::new(dir))?;
        if model.input_size() != side {
            return Err(format!("{dir} takes {} px inputs, the set holds {side} px", model.input_size()).into());
        }
        let grid = model.grid(CAMERA);
        let (mut acc, mut decoded) = (AccuracyCounter::default(), DecodedErrorCounter::default());
        let mut pick_px = Vec::with_capacity(val.len());
        for chunk in val.chunks(64) {
            let pairs = chunk
                .iter()
                .map(|s| Ok((Observation::new(size, &s.before)?, Observation::new(size, &s.after)?)))
                .collect::<Result<Vec<_>, ropeline_schemas::policy::PolicyError>>()?;
            for (p, s) in model.predict_batch(&pairs)?.iter().zip(chunk) {
                acc.add(&p.discrete, &s.label);
                let offsets = p.offsets.unwrap_or_default();
                decoded.add((&p.discrete, &offsets), (&s.label, &s.offsets));
                let (a, b) = (
                    grid.decode_with_offsets(&p.discrete, &offsets).pick(),
                    grid.decode_with_offsets(&s.label, &s.offsets).pick(),
                );
                pick_px.push((a.x - b.x).hypot(a.y - b.y));
            }
        }
        let (a, e) = (acc.finish(), decoded.finish());
        let (cw, ch) = grid.cell_size();
        pick_px.sort_by(f64::total_cmp);
        let mean_px = pick_px.iter().sum::<f64>() / pick_px.len().max(1) as f64;
        let median_px = pick_px.get(pick_px.len() / 2).copied().unwrap_or(f64::NAN);
        println!(
            "{dir} | {cw:.1} x {ch:.1} | {:.1} % / {:.1} % | {:.3} / {:.3} | {mean_px:.2} / {median_px:.2} | {:.3} | {:.3}",
            100.0 * a.pick_exact,
            100.0 * a.pick_within_one,
            e.pick_mean_cells,
            e.pick_median_cells,
            e.theta_mean_bins,
            e.length_mean_bins
        );
    }
    Ok(())
}
