//! The world's observable state and the results of its actions, as plain data.

use ropeline_schemas::TablePoint;
use serde::{Deserialize, Serialize};

/// The true state of the rope: one pose per segment, from the clamped end to the free end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RopeState {
    /// Segment centres (and orientations), clamped end first.
    pub segments: Vec<SegmentPose>,
    /// Radius of the rope, metres.
    pub radius_m: f64,
    /// Length of one segment between its two joints, metres.
    pub segment_length_m: f64,
}

/// One segment's pose in the table frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentPose {
    /// Table-frame x of the segment's centre, metres.
    pub x: f64,
    /// Table-frame y of the segment's centre, metres.
    pub y: f64,
    /// Height of the segment's centre above the table top, metres (the radius when it lies flat).
    pub z: f64,
    /// Orientation as a unit quaternion `[x, y, z, w]` rotating the segment's axis from the table's
    /// +x; `None` in a hand-made state lets `set_rope_state` derive it from the neighbours.
    #[serde(default)]
    pub orientation: Option<[f64; 4]>,
}

impl SegmentPose {
    /// The centre projected onto the table.
    pub fn table_point(&self) -> TablePoint {
        TablePoint::new(self.x, self.y)
    }

    /// Distance between two centres in 3D, metres.
    pub fn distance(&self, other: &Self) -> f64 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2) + (self.z - other.z).powi(2)).sqrt()
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite()
            && self.y.is_finite()
            && self.z.is_finite()
            && self.orientation.is_none_or(|q| q.iter().all(|v| v.is_finite()))
    }
}

impl RopeState {
    /// Table-plane distance between the first and the last segment's centres, metres.
    pub fn end_to_end_m(&self) -> f64 {
        match (self.segments.first(), self.segments.last()) {
            (Some(a), Some(b)) => a.table_point().distance(b.table_point()),
            _ => 0.0,
        }
    }

    /// Largest 3D distance between neighbouring centres, metres (the segment length when the
    /// rope is intact and straight, a little less when it bends).
    pub fn max_neighbour_distance_m(&self) -> f64 {
        self.segments
            .windows(2)
            .map(|w| w[0].distance(&w[1]))
            .fold(0.0, f64::max)
    }

    /// Lowest height of the rope's surface above the table top, metres (negative: below it).
    pub fn min_surface_height_m(&self) -> f64 {
        self.segments
            .iter()
            .map(|s| s.z - self.radius_m)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The robot's gripper, for publishing the robot's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperState {
    /// Table-frame x of the gripper's grasp point, metres.
    pub x_m: f64,
    /// Table-frame y of the gripper's grasp point, metres.
    pub y_m: f64,
    /// Height of the grasp point above the table top, metres.
    pub z_m: f64,
    /// Whether the jaws are closed.
    pub closed: bool,
    /// The segment held, if any.
    pub grasped_segment: Option<usize>,
}

/// What one pick-and-place action did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionOutcome {
    /// The segment the gripper caught, or `None` when the pick missed the rope.
    pub grasped_segment: Option<usize>,
    /// Whether the rope came to rest before the settle timeout.
    pub settled: bool,
    /// Robot clock when the action started (perception included), ns since the Unix epoch.
    pub started_at_ns: i64,
    /// Robot clock when the arm was home and the rope at rest, ns since the Unix epoch.
    pub settled_at_ns: i64,
    /// Physics steps this action took.
    pub physics_steps: u32,
    /// Whether the rope slipped out of the jaws before the drop point (pulled taut by the clamp).
    pub slipped: bool,
}

/// What one reset action did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ResetOutcome {
    /// Robot clock when the reset started, ns since the Unix epoch.
    pub started_at_ns: i64,
    /// Robot clock when the arm was home and the rope at rest, ns since the Unix epoch.
    pub settled_at_ns: i64,
    /// Physics steps the reset took.
    pub physics_steps: u32,
}
