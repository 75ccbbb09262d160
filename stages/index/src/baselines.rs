//! The paper's two baselines behind the shared [`Policy`] trait.
//!
//! - [`NearestNeighbourPolicy`]: the training pair nearest to (current, goal) in 32×32 raw RGB
//!   returns its recorded action.
//! - [`TpsRpmPolicy`]: segment the rope in both images, register the point sets with TPS-RPM, pick
//!   at the point whose deformation distance is at the 90th percentile of all points', and drop at
//!   its corresponding point in the goal image.

use ropeline_schemas::action::{MAX_LENGTH_M, MIN_LENGTH_M};
use ropeline_schemas::policy::{Observation, Policy, PolicyError};
use ropeline_schemas::{Action, CameraCalibration, PixelPoint};
use ropeline_vision::tps_rpm::{TpsRpmConfig, points_from_flat, register};
use ropeline_vision::{DEFAULT_POINT_COUNT, SegmentConfig, sample_points, segment, thumbnail};

use crate::knn::{Filter, KnnIndex};

/// The nearest-neighbour baseline over a [`KnnIndex`].
pub struct NearestNeighbourPolicy {
    pub index: KnnIndex,
    /// Which transitions may be returned (the paper searches the training set).
    pub filter: Filter,
}

impl Policy for NearestNeighbourPolicy {
    fn name(&self) -> &str {
        "nearest_neighbour"
    }

    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Action, PolicyError> {
        let bad = |e: ropeline_vision::VisionError| PolicyError::BadImage(e.to_string());
        let cur = thumbnail(current.rgb, current.size).map_err(bad)?;
        let goal = thumbnail(goal.rgb, goal.size).map_err(bad)?;
        let best = self.index.query(&cur, &goal, 1, &self.filter);
        let n = best
            .first()
            .ok_or_else(|| PolicyError::NoAction("the index has no admitted transition".into()))?;
        self.index.entries()[n.index]
            .action()
            .map_err(|e| PolicyError::NoAction(e.to_string()))
    }
}

/// The hand-engineered TPS-RPM baseline.
pub struct TpsRpmPolicy {
    pub segment: SegmentConfig,
    pub calibration: CameraCalibration,
    pub registration: TpsRpmConfig,
    /// Points sampled per rope mask.
    pub points: usize,
    /// Percentile of the deformation distances at which to pick (the paper: 0.9).
    pub percentile: f64,
}

/// What the TPS-RPM baseline decided, before it is clamped into the action space.
#[derive(Debug, Clone, PartialEq)]
pub struct TpsRpmPlan {
    pub pick: PixelPoint,
    pub drop: PixelPoint,
    /// The drag direction on the table, radians in [0, 2π).
    pub theta: f64,
    /// The drag length on the table, metres, unclamped.
    pub length_m: f64,
    /// Whether `length_m` is within the action space's [1, 15] cm (otherwise the action clamps it).
    pub in_range: bool,
}

impl TpsRpmPolicy {
    pub fn new(segment: SegmentConfig, calibration: CameraCalibration) -> Self {
        Self {
            segment,
            calibration,
            registration: TpsRpmConfig::default(),
            points: DEFAULT_POINT_COUNT,
            percentile: 0.9,
        }
    }

    fn points_of(&self, obs: &Observation<'_>, which: &str) -> Result<Vec<PixelPoint>, PolicyError> {
        let mask = segment(obs.rgb, obs.size, &self.segment).map_err(|e| PolicyError::BadImage(e.to_string()))?;
        let pts = points_from_flat(&sample_points(&mask, self.points));
        if pts.is_empty() {
            return Err(PolicyError::NoAction(format!("no rope pixels in the {which} image")));
        }
        Ok(pts)
    }

    /// Segments, registers and chooses the pick and drop points.
    pub fn plan(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<TpsRpmPlan, PolicyError> {
        let a = self.points_of(current, "current")?;
        let b = self.points_of(goal, "goal")?;
        let reg = register(&a, &b, &self.registration).map_err(|e| PolicyError::NoAction(e.to_string()))?;
        let i = percentile_index(&reg.deformation, self.percentile);
        let (pick, drop) = (a[i], b[reg.matches[i]]);
        let (p, q) = (self.calibration.to_table(pick), self.calibration.to_table(drop));
        let length_m = p.distance(q);
        let theta = Action::wrap_theta((q.y - p.y).atan2(q.x - p.x));
        let in_range = (MIN_LENGTH_M..=MAX_LENGTH_M).contains(&length_m);
        Ok(TpsRpmPlan {
            pick,
            drop,
            theta,
            length_m,
            in_range,
        })
    }
}

/// The index of the value at quantile `q` (nearest rank; ties go to the earlier point).
fn percentile_index(values: &[f64], q: f64) -> usize {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&i, &j| values[i].total_cmp(&values[j]).then(i.cmp(&j)));
    let rank = ((q.clamp(0.0, 1.0) * values.len() as f64).ceil() as usize).clamp(1, values.len().max(1)) - 1;
    order.get(rank).copied().unwrap_or(0)
}

impl Policy for TpsRpmPolicy {
    fn name(&self) -> &str {
        "tps_rpm"
    }

    /// The plan's action, its length clamped into [1, 15] cm; see [`TpsRpmPolicy::plan`] for
    /// whether it had to be (`in_range`).
    fn act(&self, current: &Observation<'_>, goal: &Observation<'_>) -> Result<Action, PolicyError> {
        let plan = self.plan(current, goal)?;
        let length = plan.length_m.clamp(MIN_LENGTH_M, MAX_LENGTH_M);
        Action::new(current.size, plan.pick, plan.theta, length).map_err(|e| PolicyError::NoAction(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::percentile_index;

    #[test]
    fn percentile_picks_the_nearest_rank() {
        let v: Vec<f64> = (0..10).map(|i| f64::from(9 - i)).collect();
        assert_eq!(percentile_index(&v, 0.9), 1); // value 8: the 9th of 10
        assert_eq!(percentile_index(&v, 1.0), 0);
        assert_eq!(percentile_index(&[3.0], 0.9), 0);
    }
}
