//! The spatial model learns a task whose pick and place follow a rule of the images: of three
//! dots on a table, the one missing from the goal image is picked, and the place is where it
//! appears (the direction and distance of its move). A model that reads the two images pixel by
//! pixel picks the right dot to within a pixel or two; one that cannot tell the images apart is
//! right one time in three, a dot's width or more away.

use std::f64::consts::TAU;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_train::spatial::{Adam, PairInput, SpatialConfig, SpatialLabel, SpatialNet};

const SIDE: usize = 32;
const TABLE: [u8; 3] = [40, 140, 60];
const DOT: [u8; 3] = [200, 30, 25];
const THETA_BINS: u32 = 8;
const LENGTH_BINS: u32 = 3;

struct Example {
    current: Vec<u8>,
    goal: Vec<u8>,
    mask: Vec<bool>,
    label: SpatialLabel,
}

fn paint(img: &mut [u8], mask: Option<&mut [bool]>, (x, y): (i64, i64)) {
    let mut mask = mask;
    for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        let i = ((y + dy) as usize) * SIDE + (x + dx) as usize;
        img[i * 3..][..3].copy_from_slice(&DOT);
        if let Some(m) = mask.as_deref_mut() {
            m[i] = true;
        }
    }
}

/// Three dots apart from each other; one of them moves by 5, 8 or 11 pixels in one of 8 directions.
fn example(rng: &mut ChaCha8Rng) -> Example {
    loop {
        let dots: Vec<(i64, i64)> = (0..3)
            .map(|_| (rng.random_range(2..28), rng.random_range(2..28)))
            .collect();
        let apart = |a: (i64, i64), b: (i64, i64)| (a.0 - b.0).abs().max((a.1 - b.1).abs()) >= 4;
        if !(apart(dots[0], dots[1]) && apart(dots[0], dots[2]) && apart(dots[1], dots[2])) {
            continue;
        }
        let (theta_bin, length_bin) = (rng.random_range(0..THETA_BINS), rng.random_range(0..LENGTH_BINS));
        let theta = (f64::from(theta_bin) + 0.5) * TAU / f64::from(THETA_BINS);
        let distance = 5.0 + 3.0 * f64::from(length_bin);
        let moved = (
            dots[0].0 + (distance * theta.cos()).round() as i64,
            dots[0].1 + (distance * theta.sin()).round() as i64,
        );
        if !(1..30).contains(&moved.0) || !(1..30).contains(&moved.1) || dots[1..].iter().any(|&d| !apart(d, moved)) {
            continue;
        }
        let mut current: Vec<u8> = std::iter::repeat_n(TABLE, SIDE * SIDE).flatten().collect();
        let mut goal = current.clone();
        let mut mask = vec![false; SIDE * SIDE];
        for &d in &dots {
            paint(&mut current, Some(&mut mask), d);
        }
        for &d in &dots[1..] {
            paint(&mut goal, None, d);
        }
        paint(&mut goal, None, moved);
        return Example {
            current,
            goal,
            mask,
            label: SpatialLabel {
                pick: (dots[0].0 as u16, dots[0].1 as u16),
                theta_bin: theta_bin as u16,
                length_bin: length_bin as u16,
            },
        };
    }
}

fn inputs(batch: &[Example]) -> Vec<PairInput<'_>> {
    batch
        .iter()
        .map(|e| PairInput {
            current: &e.current,
            goal: &e.goal,
            pick_mask: Some(&e.mask),
        })
        .collect()
}

#[test]
fn the_spatial_model_learns_a_pick_and_place_rule_of_the_images() {
    let cfg = SpatialConfig {
        input_size: SIDE as u32,
        encoder: vec![8, 16, 16],
        decoder: vec![8, 8, 16],
        hidden_dim: 32,
        theta_bins: THETA_BINS,
        length_bins: LENGTH_BINS,
        ..SpatialConfig::standard()
    };
    let mut net = SpatialNet::new(cfg, 11).unwrap();
    let mut adam = Adam::new(&net.params, 3e-3);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut first_loss = None;
    for _ in 0..400 {
        let batch: Vec<Example> = (0..16).map(|_| example(&mut rng)).collect();
        let labels: Vec<SpatialLabel> = batch.iter().map(|e| e.label).collect();
        let (losses, grads) = net.loss_and_gradients(&inputs(&batch), &labels).unwrap();
        first_loss.get_or_insert(losses.total());
        adam.update(&mut net.params, grads);
    }
    let held_out: Vec<Example> = (0..100)
        .map(|_| example(&mut ChaCha8Rng::seed_from_u64(rng.random())))
        .collect();
    let predicted = net.predict(&inputs(&held_out)).unwrap();
    let pick_error: f64 = held_out
        .iter()
        .zip(&predicted)
        .map(|(e, p)| {
            let (dx, dy) = (
                f64::from(e.label.pick.0) - f64::from(p.label.pick.0),
                f64::from(e.label.pick.1) - f64::from(p.label.pick.1),
            );
            dx.hypot(dy)
        })
        .sum::<f64>()
        / held_out.len() as f64;
    let theta_right = held_out
        .iter()
        .zip(&predicted)
        .filter(|(e, p)| e.label.theta_bin == p.label.theta_bin)
        .count();
    eprintln!("held out: mean pick error {pick_error:.2} px, direction right in {theta_right} of 100");
    assert!(
        pick_error < 2.0,
        "mean pick error {pick_error:.2} px (first loss {first_loss:?})"
    );
    assert!(
        theta_right >= 50,
        "direction right in {theta_right} of 100 (chance: 12)"
    );
}
