//! The statistics of `meta/stats.json`, as LeRobot's `compute_stats` lays them out: per feature
//! `min`, `max`, `mean`, `std` (population) with the feature's shape, and `count` as `[n]`; image
//! features per channel, scaled to [0, 1], shaped `(3, 1, 1)`. Computed exactly over every
//! exported value (LeRobot samples images; an exact figure is within its estimate).

use serde_json::{Value, json};

/// Running statistics of a vector feature of fixed length (1 for a scalar).
#[derive(Debug, Clone)]
pub(crate) struct Running {
    count: u64,
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
}

impl Running {
    pub(crate) fn new(len: usize) -> Self {
        Self {
            count: 0,
            sum: vec![0.0; len],
            sum_sq: vec![0.0; len],
            min: vec![f64::INFINITY; len],
            max: vec![f64::NEG_INFINITY; len],
        }
    }

    /// Adds one value (one sample of every component).
    pub(crate) fn push(&mut self, values: &[f64]) {
        self.count += 1;
        for (i, &v) in values.iter().enumerate().take(self.sum.len()) {
            self.sum[i] += v;
            self.sum_sq[i] += v * v;
            self.min[i] = self.min[i].min(v);
            self.max[i] = self.max[i].max(v);
        }
    }

    pub(crate) fn to_json(&self) -> Value {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std: Vec<f64> = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(sq, m)| (sq / n - m * m).max(0.0).sqrt())
            .collect();
        let finite = |v: &[f64]| {
            v.iter()
                .map(|x| if x.is_finite() { *x } else { 0.0 })
                .collect::<Vec<_>>()
        };
        json!({
            "min": finite(&self.min),
            "max": finite(&self.max),
            "mean": mean,
            "std": std,
            "count": [self.count],
        })
    }
}

/// Per-channel pixel statistics of one RGB image or of many.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ChannelStats {
    /// Images counted (LeRobot's `count` for an image feature).
    pub(crate) images: u64,
    pixels: u64,
    sum: [u64; 3],
    sum_sq: [u64; 3],
    min: [u8; 3],
    max: [u8; 3],
}

impl Default for ChannelStats {
    fn default() -> Self {
        Self {
            images: 0,
            pixels: 0,
            sum: [0; 3],
            sum_sq: [0; 3],
            min: [u8::MAX; 3],
            max: [0; 3],
        }
    }
}

impl ChannelStats {
    /// The statistics of one `rgb8` image (row-major, 3 bytes a pixel).
    pub(crate) fn of_image(rgb: &[u8]) -> Self {
        let mut s = Self {
            images: 1,
            ..Self::default()
        };
        for px in rgb.chunks_exact(3) {
            for (c, &v) in px.iter().enumerate() {
                s.sum[c] += u64::from(v);
                s.sum_sq[c] += u64::from(v) * u64::from(v);
                s.min[c] = s.min[c].min(v);
                s.max[c] = s.max[c].max(v);
            }
            s.pixels += 1;
        }
        s
    }

    /// Adds `other` as if its images had been seen `times` times (a frame several rows use).
    pub(crate) fn add(&mut self, other: &Self, times: u64) {
        self.images += other.images * times;
        self.pixels += other.pixels * times;
        for c in 0..3 {
            self.sum[c] += other.sum[c] * times;
            self.sum_sq[c] += other.sum_sq[c] * times;
            self.min[c] = self.min[c].min(other.min[c]);
            self.max[c] = self.max[c].max(other.max[c]);
        }
    }

    /// `{min, max, mean, std}` each shaped `(3, 1, 1)` in [0, 1], and `count` `[images]`.
    pub(crate) fn to_json(&self) -> Value {
        let n = self.pixels.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|&s| s as f64 / n / 255.0).collect();
        let std: Vec<f64> = (0..3)
            .map(|c| {
                let m = self.sum[c] as f64 / n;
                (self.sum_sq[c] as f64 / n - m * m).max(0.0).sqrt() / 255.0
            })
            .collect();
        let shaped = |v: Vec<f64>| Value::from(v.into_iter().map(|x| json!([[x]])).collect::<Vec<_>>());
        json!({
            "min": shaped(self.min.iter().map(|&v| f64::from(v) / 255.0).collect()),
            "max": shaped(self.max.iter().map(|&v| f64::from(v) / 255.0).collect()),
            "mean": shaped(mean),
            "std": shaped(std),
            "count": [self.images],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_are_population_moments() {
        let mut r = Running::new(2);
        for v in [[1.0, 10.0], [2.0, 10.0], [3.0, 40.0]] {
            r.push(&v);
        }
        let j = r.to_json();
        assert_eq!(j["count"], json!([3]));
        assert_eq!(j["min"], json!([1.0, 10.0]));
        assert_eq!(j["max"], json!([3.0, 40.0]));
        assert_eq!(j["mean"], json!([2.0, 20.0]));
        let std = j["std"][0].as_f64().unwrap();
        assert!((std - (2.0f64 / 3.0).sqrt()).abs() < 1e-12, "{std}");
    }

    #[test]
    fn channel_stats_are_per_channel_in_unit_range_and_weighted_by_use() {
        // Two pixels: (0, 255, 51) and (255, 255, 51).
        let one = ChannelStats::of_image(&[0, 255, 51, 255, 255, 51]);
        let mut all = ChannelStats::default();
        all.add(&one, 2);
        let j = all.to_json();
        assert_eq!(j["count"], json!([2]));
        assert_eq!(j["mean"], json!([[[0.5]], [[1.0]], [[0.2]]]));
        assert_eq!(j["min"], json!([[[0.0]], [[1.0]], [[0.2]]]));
        assert_eq!(j["max"], json!([[[1.0]], [[1.0]], [[0.2]]]));
        assert_eq!(j["std"], json!([[[0.5]], [[0.0]], [[0.0]]]));
    }
}
