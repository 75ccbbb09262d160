//! Accuracy of predicted action bins against the recorded ones, the way the training card reports
//! it: exact and within-one for each head. Shared by the model's validation and by the baselines, so
//! every number in the card is computed by the same code.

use ropeline_schemas::DiscreteAction;
use serde::{Deserialize, Serialize};

/// Fractions in [0, 1] over `samples` validation pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Accuracy {
    pub samples: u64,
    /// The predicted 20×20 cell is the recorded one.
    pub pick_exact: f64,
    /// Within one cell (Chebyshev distance ≤ 1).
    pub pick_within_one: f64,
    pub theta_exact: f64,
    /// Within one bin, circularly (bin 35 neighbours bin 0).
    pub theta_within_one: f64,
    pub length_exact: f64,
    pub length_within_one: f64,
}

/// Running counts behind an [`Accuracy`].
#[derive(Debug, Clone, Copy, Default)]
pub struct AccuracyCounter {
    samples: u64,
    hits: [u64; 6],
}

impl AccuracyCounter {
    pub fn add(&mut self, predicted: &DiscreteAction, truth: &DiscreteAction) {
        self.samples += 1;
        let checks = [
            predicted.pick == truth.pick,
            predicted.pick.cell_distance(truth.pick) <= 1,
            predicted.theta == truth.theta,
            predicted.theta.circular_distance(truth.theta) <= 1,
            predicted.length == truth.length,
            predicted.length.distance(truth.length) <= 1,
        ];
        for (h, c) in self.hits.iter_mut().zip(checks) {
            *h += u64::from(c);
        }
    }

    pub fn finish(&self) -> Accuracy {
        let f = |i: usize| {
            if self.samples == 0 {
                0.0
            } else {
                self.hits[i] as f64 / self.samples as f64
            }
        };
        Accuracy {
            samples: self.samples,
            pick_exact: f(0),
            pick_within_one: f(1),
            theta_exact: f(2),
            theta_within_one: f(3),
            length_exact: f(4),
            length_within_one: f(5),
        }
    }
}

/// The accuracy of guessing uniformly at random, computed exactly (not sampled): the expected
/// fraction of hits for each check over the recorded labels.
pub fn uniform_chance(truths: &[DiscreteAction]) -> Accuracy {
    use ropeline_schemas::action::{LENGTH_BINS, PICK_CLASSES, PICK_GRID, THETA_BINS};
    if truths.is_empty() {
        return Accuracy::default();
    }
    let n = truths.len() as f64;
    let pick_nbhd: f64 = truths
        .iter()
        .map(|t| {
            let rows = neighbours_in_range(t.pick.row(), PICK_GRID);
            let cols = neighbours_in_range(t.pick.col(), PICK_GRID);
            f64::from(rows * cols)
        })
        .sum::<f64>()
        / n;
    let len_nbhd: f64 = truths
        .iter()
        .map(|t| f64::from(neighbours_in_range(t.length.index(), LENGTH_BINS)))
        .sum::<f64>()
        / n;
    Accuracy {
        samples: truths.len() as u64,
        pick_exact: 1.0 / f64::from(PICK_CLASSES),
        pick_within_one: pick_nbhd / f64::from(PICK_CLASSES),
        theta_exact: 1.0 / f64::from(THETA_BINS),
        theta_within_one: 3.0 / f64::from(THETA_BINS),
        length_exact: 1.0 / f64::from(LENGTH_BINS),
        length_within_one: len_nbhd / f64::from(LENGTH_BINS),
    }
}

/// How many of `i-1, i, i+1` lie in `0..n`.
fn neighbours_in_range(i: u32, n: u32) -> u32 {
    1 + u32::from(i > 0) + u32::from(i + 1 < n)
}

/// The accuracy of always answering the most frequent training bin of each head (a stronger
/// "chance" than uniform guessing when the labels are unbalanced).
pub fn majority_class(train: &[DiscreteAction], val: &[DiscreteAction]) -> Accuracy {
    use std::collections::HashMap;
    fn mode<K: std::hash::Hash + Eq + Copy + Ord>(it: impl Iterator<Item = K>) -> Option<K> {
        let mut counts: HashMap<K, u64> = HashMap::new();
        for k in it {
            *counts.entry(k).or_default() += 1;
        }
        counts
            .into_iter()
            .max_by_key(|&(k, c)| (c, std::cmp::Reverse(k)))
            .map(|(k, _)| k)
    }
    let (Some(pick), Some(theta), Some(length)) = (
        mode(train.iter().map(|a| a.pick.index())),
        mode(train.iter().map(|a| a.theta.index())),
        mode(train.iter().map(|a| a.length.index())),
    ) else {
        return Accuracy::default();
    };
    let guess = DiscreteAction {
        pick: ropeline_schemas::action::PickClass::new(pick).expect("a recorded class"),
        theta: ropeline_schemas::action::ThetaBin::new(theta).expect("a recorded bin"),
        length: ropeline_schemas::action::LengthBin::new(length).expect("a recorded bin"),
    };
    let mut c = AccuracyCounter::default();
    for t in val {
        c.add(&guess, t);
    }
    c.finish()
}
