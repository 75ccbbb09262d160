//! How an open rope is closed into a loop before its knot type is read (see the
//! [verdict](super::verdict) for why two closures are used, and why not a lift overhead).

use ropeline_schemas::seeded::SplitMix64;

/// One way of joining the rope's free end back to its clamped end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Closure {
    /// The clamp closure: the clamped end goes straight down into the table, the free end is drawn
    /// out horizontally (at its own height, along its last segment) beyond the whole rope, then
    /// down, and the two are joined beneath the table. This is the closure the physical setup
    /// gives: the clamped end is held in a block on the table, so nothing can pass round it
    /// above, and a free end pulled out along itself slides over and under what it meets.
    Clamp,
    /// One closure of the stochastic closure (Millett, Dobay and Stasiak 2005): both ends are
    /// joined by straight segments to a single point far from the rope in this direction (a unit
    /// vector; any other length is normalised).
    FarPoint([f64; 3]),
    /// Both ends lifted straight up above everything and joined there by a path that runs out of
    /// the rope's bounding box, away from its centroid, along it far outside and back. It adds no
    /// crossing with the rope, so the diagram is the rope's own; the verdict does not use it (see
    /// [`super::verdict`]).
    Overhead,
}

/// Straight up: the far-point closure that lifts both ends overhead.
pub const UP: [f64; 3] = [0.0, 0.0, 1.0];

/// How far the far point lies, in units of the rope's extent: far enough that the joining
/// segments are straight rays for every crossing they make with the rope.
const FAR_POINT_EXTENTS: f64 = 100.0;

/// The bounding box and centroid of a polyline.
struct Extent {
    lo: [f64; 3],
    hi: [f64; 3],
    centroid: [f64; 3],
}

impl Extent {
    fn of(points: &[[f64; 3]]) -> Self {
        let mut e = Self {
            lo: [f64::INFINITY; 3],
            hi: [f64::NEG_INFINITY; 3],
            centroid: [0.0; 3],
        };
        let n = points.len().max(1) as f64;
        for p in points {
            for (k, &v) in p.iter().enumerate() {
                e.lo[k] = e.lo[k].min(v);
                e.hi[k] = e.hi[k].max(v);
                e.centroid[k] += v / n;
            }
        }
        e
    }

    /// Diagonal of the box in the table plane.
    fn plane_diagonal(&self) -> f64 {
        (self.hi[0] - self.lo[0]).hypot(self.hi[1] - self.lo[1])
    }

    /// A length larger than the box in every direction.
    fn scale(&self) -> f64 {
        self.plane_diagonal() + (self.hi[2] - self.lo[2]) + 1.0
    }
}

impl Closure {
    /// The closing path's interior points, walked from the rope's free end (the last point) back
    /// to its clamped end (the first); the rope's own points are not repeated. Empty for fewer
    /// than two points. The points must be finite.
    pub fn path(&self, points: &[[f64; 3]]) -> Vec<[f64; 3]> {
        let (Some(&first), Some(&last)) = (points.first(), points.last()) else {
            return Vec::new();
        };
        if points.len() < 2 {
            return Vec::new();
        }
        let extent = Extent::of(points);
        match *self {
            Self::Clamp => clamp_path(points, first, last, &extent),
            Self::FarPoint(direction) => far_point_path(direction, &extent),
            Self::Overhead => overhead_path(first, last, &extent),
        }
    }
}

/// The free end drawn out horizontally beyond the rope, then down below the table, and beneath it
/// to below the clamped end (from where a vertical rises to it).
fn clamp_path(points: &[[f64; 3]], first: [f64; 3], last: [f64; 3], extent: &Extent) -> Vec<[f64; 3]> {
    let out = draw_out_direction(points, first, last);
    let far = 2.0 * extent.plane_diagonal() + 1.0;
    let bottom = extent.lo[2] - extent.scale();
    let drawn = [last[0] + far * out[0], last[1] + far * out[1], last[2]];
    vec![drawn, [drawn[0], drawn[1], bottom], [first[0], first[1], bottom]]
}

/// The free end's direction out of the rope in the table plane: along its last segment, or away
/// from the clamped end where that segment stands vertical, or +x where the ends coincide too.
fn draw_out_direction(points: &[[f64; 3]], first: [f64; 3], last: [f64; 3]) -> [f64; 2] {
    let before = points[points.len() - 2];
    let candidates = [
        [last[0] - before[0], last[1] - before[1]],
        [last[0] - first[0], last[1] - first[1]],
    ];
    candidates
        .into_iter()
        .find_map(|d| {
            let len = d[0].hypot(d[1]);
            (len > 1e-9).then(|| [d[0] / len, d[1] / len])
        })
        .unwrap_or([1.0, 0.0])
}

/// Up from the free end to above the rope, out perpendicular to the line between the ends (away
/// from the centroid), across, back and down to the clamped end. Ends stacked one above the other
/// need no path: the vertical between them projects to a point.
fn overhead_path(first: [f64; 3], last: [f64; 3], extent: &Extent) -> Vec<[f64; 3]> {
    let scale = extent.scale();
    let top = extent.hi[2] + scale;
    let far = 2.0 * extent.plane_diagonal() + 1.0;
    let ab = [first[0] - last[0], first[1] - last[1]];
    let gap = ab[0].hypot(ab[1]);
    if !(gap > 1e-12 * scale && gap.is_finite()) {
        return Vec::new();
    }
    let mut d = [-ab[1] / gap, ab[0] / gap];
    let mid = [
        (first[0] + last[0]) / 2.0 - extent.centroid[0],
        (first[1] + last[1]) / 2.0 - extent.centroid[1],
    ];
    if d[0] * mid[0] + d[1] * mid[1] < 0.0 {
        d = [-d[0], -d[1]];
    }
    vec![
        [last[0], last[1], top],
        [last[0] + far * d[0], last[1] + far * d[1], top],
        [first[0] + far * d[0], first[1] + far * d[1], top],
        [first[0], first[1], top],
    ]
}

/// The single far point the two ends are joined to.
fn far_point_path(direction: [f64; 3], extent: &Extent) -> Vec<[f64; 3]> {
    let norm = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
    let unit = if norm > 0.0 && norm.is_finite() {
        direction.map(|d| d / norm)
    } else {
        UP
    };
    let r = FAR_POINT_EXTENTS * extent.scale();
    vec![[0, 1, 2].map(|k| extent.centroid[k] + r * unit[k])]
}

/// `count` directions drawn uniformly on the unit sphere from `seed` (the same seed gives the same
/// directions, so a share of closures is reproducible).
pub fn random_directions(count: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = SplitMix64::new(seed);
    (0..count)
        .map(|_| {
            // Archimedes: z uniform on [-1, 1] and the azimuth uniform give a uniform sphere.
            let z = 2.0 * rng.unit() - 1.0;
            let phi = std::f64::consts::TAU * rng.unit();
            let r = (1.0 - z * z).max(0.0).sqrt();
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_directions_are_unit_vectors_spread_over_the_sphere() {
        let dirs = random_directions(2000, 3);
        let mut mean = [0.0; 3];
        for d in &dirs {
            let norm = d.iter().map(|c| c * c).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-12, "{d:?}");
            for (m, c) in mean.iter_mut().zip(d) {
                *m += c / dirs.len() as f64;
            }
        }
        assert!(mean.iter().all(|m| m.abs() < 0.05), "{mean:?}");
        assert!(dirs.iter().any(|d| d[2] < -0.5), "directions below the table too");
    }

    #[test]
    fn the_clamp_closure_draws_the_free_end_out_along_itself_and_returns_beneath_the_rope() {
        let rope = [[0.0, 0.0, 0.01], [0.1, 0.0, 0.02], [0.1, 0.1, 0.01]];
        let path = Closure::Clamp.path(&rope);
        assert_eq!(path.len(), 3);
        let drawn = path[0];
        assert_eq!(drawn[0], 0.1, "drawn along the last segment (+y)");
        assert!(drawn[1] > 0.1 + 0.1 && drawn[2] == 0.01, "{drawn:?}");
        assert!(
            path[1][2] < 0.0 && path[2][2] == path[1][2],
            "beneath the table: {path:?}"
        );
        assert_eq!([path[2][0], path[2][1]], [0.0, 0.0], "below the clamped end");
    }

    #[test]
    fn a_far_point_lies_far_out_in_its_direction() {
        let rope = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let p = Closure::FarPoint([0.0, 0.0, -2.0]).path(&rope);
        assert_eq!(p.len(), 1);
        assert!(p[0][2] < -50.0 && (p[0][0] - 0.5).abs() < 1e-9, "{p:?}");
        assert!(Closure::FarPoint(UP).path(&rope[..1]).is_empty());
    }
}
