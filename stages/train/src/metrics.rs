//! Accuracy of predicted action bins against the recorded ones, the way the training card reports
//! it: exact and within-one for each head. Shared by the model's validation and by the baselines, so
//! every number in the card is computed by the same code. And how far the decoded actions lie from
//! the recorded ones ([`DecodedError`]), which is what decoding at the bins' centres costs.

use ropeline_schemas::action::THETA_BINS;
use ropeline_schemas::{BinOffsets, DiscreteAction};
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

/// How far the decoded actions lie from the recorded ones over `samples` validation pairs, each
/// action taken at its bins plus its offsets (a model without offsets decodes at the bins'
/// centres). Units of the bins: pick cells (12 px of a 240-px camera image), direction bins (10°),
/// length bins (14 mm).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DecodedError {
    pub samples: u64,
    /// Mean Euclidean distance between the decoded and the recorded pick, cells.
    pub pick_mean_cells: f64,
    pub pick_median_cells: f64,
    /// Mean circular difference of the directions, bins.
    pub theta_mean_bins: f64,
    /// Mean absolute difference of the lengths, bins.
    pub length_mean_bins: f64,
}

/// Running sums behind a [`DecodedError`].
#[derive(Debug, Clone, Default)]
pub struct DecodedErrorCounter {
    pick: Vec<f64>,
    theta_sum: f64,
    length_sum: f64,
}

impl DecodedErrorCounter {
    pub fn add(&mut self, predicted: (&DiscreteAction, &BinOffsets), truth: (&DiscreteAction, &BinOffsets)) {
        let place = |(d, o): (&DiscreteAction, &BinOffsets)| {
            let o = BinOffsets::clamped(o.to_array());
            [
                f64::from(d.pick.col()) + 0.5 + f64::from(o.pick_dx),
                f64::from(d.pick.row()) + 0.5 + f64::from(o.pick_dy),
                f64::from(d.theta.index()) + 0.5 + f64::from(o.theta),
                f64::from(d.length.index()) + 0.5 + f64::from(o.length),
            ]
        };
        let (p, t) = (place(predicted), place(truth));
        self.pick.push((p[0] - t[0]).hypot(p[1] - t[1]));
        let bins = f64::from(THETA_BINS);
        let d = (p[2] - t[2]).rem_euclid(bins);
        self.theta_sum += d.min(bins - d);
        self.length_sum += (p[3] - t[3]).abs();
    }

    pub fn finish(&self) -> DecodedError {
        let n = self.pick.len();
        if n == 0 {
            return DecodedError::default();
        }
        let mut sorted = self.pick.clone();
        sorted.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            sorted[n / 2]
        } else {
            0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
        };
        DecodedError {
            samples: n as u64,
            pick_mean_cells: self.pick.iter().sum::<f64>() / n as f64,
            pick_median_cells: median,
            theta_mean_bins: self.theta_sum / n as f64,
            length_mean_bins: self.length_sum / n as f64,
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

#[cfg(test)]
mod decoded_error_tests {
    use ropeline_schemas::{LengthBin, PickClass, ThetaBin};

    use super::*;

    fn action(cell: (u32, u32), theta: u32, length: u32) -> DiscreteAction {
        DiscreteAction {
            pick: PickClass::from_cell(cell.0, cell.1).unwrap(),
            theta: ThetaBin::new(theta).unwrap(),
            length: LengthBin::new(length).unwrap(),
        }
    }

    #[test]
    fn errors_are_measured_in_bins_from_each_actions_own_place() {
        let mut c = DecodedErrorCounter::default();
        let truth = action((5, 5), 0, 3);
        let off = BinOffsets {
            pick_dx: 0.5,
            pick_dy: 0.0,
            theta: -0.5,
            length: 0.25,
        };
        // The centres of the same bins: half a cell, half a bin, a quarter of a bin away.
        c.add((&truth, &BinOffsets::default()), (&truth, &off));
        // Three cells right and four down is five cells; bin 35 against bin 0 is one bin.
        c.add(
            (&action((9, 8), 35, 3), &BinOffsets::default()),
            (&truth, &BinOffsets::default()),
        );
        // The right offsets give back the recorded action.
        c.add((&truth, &off), (&truth, &off));
        let e = c.finish();
        assert_eq!(e.samples, 3);
        assert!((e.pick_mean_cells - 5.5 / 3.0).abs() < 1e-9, "{e:?}");
        assert!((e.pick_median_cells - 0.5).abs() < 1e-9, "{e:?}");
        assert!((e.theta_mean_bins - 1.5 / 3.0).abs() < 1e-9, "{e:?}");
        assert!((e.length_mean_bins - 0.25 / 3.0).abs() < 1e-6, "{e:?}");
        assert_eq!(DecodedErrorCounter::default().finish(), DecodedError::default());
    }
}
