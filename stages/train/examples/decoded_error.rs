//! How far saved models' decoded actions lie from the recorded ones on a shard set's validation
//! pairs, beside their class accuracy: what decoding at the bins' centres costs, and what bin
//! offsets win back.
//!
//! `cargo run --release -p ropeline-train --example decoded_error -- SHARD_SET_DIR MODEL_DIR...`

use std::path::Path;

use ropeline_schemas::policy::Observation;
use ropeline_schemas::{ImageSize, Split};
use ropeline_shard::{ReadOptions, Sample, ShardSet};
use ropeline_train::{AccuracyCounter, DecodedErrorCounter, InverseModel};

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
        "{} validation pairs of {}; errors in bins (a cell is 12 px of the 240-px camera image)",
        val.len(),
        set.id()
    );
    println!("model | pick exact / ±1 | pick error mean / median, cells | θ error, bins | length error, bins");
    for dir in models {
        let model = InverseModel::load(Path::new(dir))?;
        if model.input_size() != side {
            return Err(format!("{dir} takes {} px inputs, the set holds {side} px", model.input_size()).into());
        }
        let (mut acc, mut decoded) = (AccuracyCounter::default(), DecodedErrorCounter::default());
        for chunk in val.chunks(64) {
            let pairs = chunk
                .iter()
                .map(|s| Ok((Observation::new(size, &s.before)?, Observation::new(size, &s.after)?)))
                .collect::<Result<Vec<_>, ropeline_schemas::policy::PolicyError>>()?;
            for (p, s) in model.predict_batch(&pairs)?.iter().zip(chunk) {
                acc.add(&p.discrete, &s.label);
                decoded.add((&p.discrete, &p.offsets.unwrap_or_default()), (&s.label, &s.offsets));
            }
        }
        let (a, e) = (acc.finish(), decoded.finish());
        println!(
            "{dir} | {:.1} % / {:.1} % | {:.3} / {:.3} | {:.3} | {:.3}",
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
