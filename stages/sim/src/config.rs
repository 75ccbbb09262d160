//! Every physical, optical and timing parameter of the rope world, with presets for the paper's
//! three ropes (red training rope, stiffer white jute, thinner and softer black cotton) and its two
//! tables (green training cloth, white test background).

use std::str::FromStr;

use ropeline_schemas::{CameraCalibration, ImageSize};
use serde::{Deserialize, Serialize};

use crate::error::SimError;

/// An sRGB colour, 8 bits per channel.
pub type Rgb = [u8; 3];

/// The whole simulator configuration. `Default` is the paper's training setup: the red rope on the
/// green table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct SimConfig {
    /// The rope: geometry, mass, stiffness, surface.
    pub rope: RopeConfig,
    /// The table the rope lies on, and the clamp that holds the rope's first end.
    pub table: TableConfig,
    /// The top-down camera and its lighting.
    pub camera: CameraConfig,
    /// Solver settings, gripper motion and stability limits.
    pub physics: PhysicsConfig,
    /// How long the robot takes, for the simulated robot clock.
    pub timing: RobotTiming,
}

/// The paper's three ropes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RopePreset {
    /// The red rope all training data was collected with.
    #[default]
    Red,
    /// A white jute rope, significantly stiffer than the red one.
    WhiteJute,
    /// A black cotton rope, significantly thinner and less stiff than the red one.
    BlackCotton,
}

/// The paper's two table backgrounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TablePreset {
    /// The green cloth of all training data.
    #[default]
    Green,
    /// The white background the trained model failed on.
    White,
}

impl FromStr for RopePreset {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "red" => Ok(Self::Red),
            "white_jute" => Ok(Self::WhiteJute),
            "black_cotton" => Ok(Self::BlackCotton),
            other => Err(SimError::InvalidConfig(format!(
                "unknown rope preset {other:?}; use one of \"red\", \"white_jute\", \"black_cotton\""
            ))),
        }
    }
}

impl FromStr for TablePreset {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "green" => Ok(Self::Green),
            "white" => Ok(Self::White),
            other => Err(SimError::InvalidConfig(format!(
                "unknown table preset {other:?}; use one of \"green\", \"white\""
            ))),
        }
    }
}

/// The rope: a chain of `segments` capsules joined end to end by spherical joints.
///
/// Bending model: each joint carries an angular spring-damper toward the straight (rest) pose, a
/// force-based joint motor on all three rotational axes: torque = `bending_stiffness_nm_per_rad` ·
/// angle + `bending_damping_nms_per_rad` · relative angular speed. A real rope also holds bends by
/// friction with the table, which the contact model provides, so a soft rope stays where it is put
/// and a stiff one springs back into wider curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RopeConfig {
    /// Length of the rope along its axis, metres (sum of the segment lengths, caps excluded).
    pub length_m: f64,
    /// Number of capsule segments (the first is held by the clamp).
    pub segments: usize,
    /// Radius of the rope, metres (thickness is twice this).
    pub radius_m: f64,
    /// Mass of the whole rope, kilograms (spread evenly over the segments).
    pub mass_kg: f64,
    /// Bending spring at each joint, newton-metres per radian of bend.
    pub bending_stiffness_nm_per_rad: f64,
    /// Bending damper at each joint, newton-metre-seconds per radian.
    pub bending_damping_nms_per_rad: f64,
    /// Linear velocity damping of each segment (air drag), 1/s.
    pub linear_damping_per_s: f64,
    /// Angular velocity damping of each segment, 1/s.
    pub angular_damping_per_s: f64,
    /// Coulomb friction coefficient of the rope's surface (combined with the table's by averaging).
    pub friction: f64,
    /// Restitution (bounciness) of the rope, 0 to 1 (combined with the table's by averaging).
    pub restitution: f64,
    /// Standard deviation of the change of heading from one segment to the next in the seeded
    /// initial shape, radians (0 starts every world with a straight rope).
    pub initial_bend_std_rad: f64,
    /// Colour of the rope under full light.
    pub colour: Rgb,
}

impl Default for RopeConfig {
    fn default() -> Self {
        Self::preset(RopePreset::Red)
    }
}

impl RopeConfig {
    /// The rope of a preset.
    pub fn preset(preset: RopePreset) -> Self {
        let red = Self {
            length_m: 0.75,
            segments: 30,
            radius_m: 0.0065,
            mass_kg: 0.05,
            bending_stiffness_nm_per_rad: 2.0e-4,
            bending_damping_nms_per_rad: 2.0e-5,
            linear_damping_per_s: 0.5,
            angular_damping_per_s: 2.0,
            friction: 0.8,
            restitution: 0.0,
            initial_bend_std_rad: 0.2,
            colour: [196, 28, 36],
        };
        match preset {
            RopePreset::Red => red,
            RopePreset::WhiteJute => Self {
                radius_m: 0.0075,
                mass_kg: 0.07,
                bending_stiffness_nm_per_rad: 2.0e-3,
                bending_damping_nms_per_rad: 1.0e-4,
                friction: 1.0,
                colour: [226, 218, 192],
                ..red
            },
            RopePreset::BlackCotton => Self {
                radius_m: 0.0040,
                mass_kg: 0.025,
                bending_stiffness_nm_per_rad: 3.0e-5,
                bending_damping_nms_per_rad: 5.0e-6,
                friction: 0.7,
                colour: [34, 32, 36],
                ..red
            },
        }
    }

    /// Length of one segment between joints, metres.
    pub fn segment_length_m(&self) -> f64 {
        self.length_m / self.segments.max(1) as f64
    }
}

/// The table: a large fixed slab whose top is the plane z = 0, and the clamp on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TableConfig {
    /// Half the side of the (square) table slab, metres; the rope cannot fall off it.
    pub half_extent_m: f64,
    /// Coulomb friction coefficient of the table's surface.
    pub friction: f64,
    /// Restitution of the table, 0 to 1.
    pub restitution: f64,
    /// Colour of the table cloth under full light.
    pub colour: Rgb,
    /// The clamp that holds the rope's first segment.
    pub clamp: ClampConfig,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self::preset(TablePreset::Green)
    }
}

impl TableConfig {
    /// The table of a preset.
    pub fn preset(preset: TablePreset) -> Self {
        let colour = match preset {
            TablePreset::Green => [52, 128, 70],
            TablePreset::White => [232, 232, 226],
        };
        Self {
            half_extent_m: 1.5,
            friction: 0.8,
            restitution: 0.0,
            colour,
            clamp: ClampConfig::default(),
        }
    }
}

/// The clamp: a block on the table holding the rope's first segment, as in the paper's setup.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClampConfig {
    /// Table-frame x of the rope's clamped end, metres.
    pub x_m: f64,
    /// Table-frame y of the rope's clamped end, metres.
    pub y_m: f64,
    /// Direction the rope leaves the clamp, radians counter-clockwise from +x; the reset action
    /// pulls the rope straight along it.
    pub direction_rad: f64,
    /// Size of the block along the rope, metres.
    pub length_m: f64,
    /// Size of the block across the rope, metres.
    pub width_m: f64,
    /// Height of the block above the table, metres.
    pub height_m: f64,
    /// Colour of the block under full light.
    pub colour: Rgb,
}

impl Default for ClampConfig {
    fn default() -> Self {
        Self {
            x_m: -0.37,
            y_m: 0.0,
            direction_rad: 0.0,
            length_m: 0.03,
            width_m: 0.045,
            height_m: 0.03,
            colour: [128, 128, 132],
        }
    }
}

/// The camera: orthographic, looking straight down at the table's origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Width of table the image spans, metres (square pixels).
    pub table_width_m: f64,
    /// Height of the camera above the table, metres; depth is measured from it.
    pub height_m: f64,
    /// Direction toward the light (need not be unit length; z must be positive).
    pub light_direction: [f64; 3],
    /// Fraction of light that is ambient (reaches every surface, shadowed or not), 0 to 1.
    pub ambient: f64,
    /// Fraction of the direct light a shadow removes, 0 to 1.
    pub shadow_strength: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width_px: 240,
            height_px: 240,
            table_width_m: 0.9,
            height_m: 1.0,
            light_direction: [-0.45, 0.55, 1.0],
            ambient: 0.35,
            shadow_strength: 0.45,
        }
    }
}

/// Solver settings, the gripper's motion in the simulation, and the stability limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PhysicsConfig {
    /// Physics time step, seconds.
    pub timestep_s: f64,
    /// Gravitational acceleration, metres per second squared (pointing down, −z).
    pub gravity_m_s2: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Internal PGS iterations per solver iteration; more keep the jointed rope from stretching
    /// under the gripper's pull better than smaller steps do.
    pub internal_pgs_iterations: usize,
    /// The length the solver's tolerances are scaled to, metres (rapier's `length_unit`; its
    /// tolerances are tuned for 1 m objects, this rope is centimetres thick).
    pub length_unit_m: f64,
    /// Speed of the simulated gripper while it carries the rope, metres per second. The robot
    /// clock uses `RobotTiming::arm_speed_m_s` instead: the rope's motion is quasi-static either
    /// way, and simulating the real arm's slow motion step by step would only cost time.
    pub gripper_speed_m_s: f64,
    /// Height the gripper lifts the rope above the pick point and carries it at, metres (5 cm).
    pub lift_height_m: f64,
    /// How far from the rope's surface (horizontally) the gripper's jaws still catch it, metres.
    pub gripper_reach_m: f64,
    /// If the grasped point lags the gripper by more than this (the rope is pulled taut against
    /// the clamp), the rope slips out of the jaws, metres.
    pub grip_slip_m: f64,
    /// The rope is at rest when every segment is slower than this, metres per second. Strands
    /// lying on other strands keep a contact jitter of 5–10 mm/s (under 0.2 mm a step, far below a
    /// pixel), so a stricter threshold only waits for the timeout.
    pub settle_speed_m_s: f64,
    /// Give up waiting for rest after this long, seconds of simulated time.
    pub settle_timeout_s: f64,
    /// The reset drags the free end to this fraction of the rope's reach from the clamp (just short
    /// of taut, so the rope lies straight without the gripper tugging at the clamp).
    pub reset_pull_fraction: f64,
    /// Unstable if any segment is faster than this after settling, metres per second.
    pub max_speed_m_s: f64,
    /// Unstable if any segment's lowest point is further below the table top than this, metres.
    pub max_table_penetration_m: f64,
    /// Unstable if any joint's two anchors are further apart than this fraction of a segment.
    pub max_joint_gap_fraction: f64,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            timestep_s: 1.0 / 60.0,
            gravity_m_s2: 9.81,
            solver_iterations: 4,
            internal_pgs_iterations: 4,
            length_unit_m: 0.1,
            gripper_speed_m_s: 0.3,
            lift_height_m: 0.05,
            gripper_reach_m: 0.008,
            grip_slip_m: 0.02,
            settle_speed_m_s: 0.01,
            settle_timeout_s: 3.0,
            reset_pull_fraction: 0.95,
            max_speed_m_s: 10.0,
            max_table_penetration_m: 0.004,
            max_joint_gap_fraction: 0.3,
        }
    }
}

/// How long a Baxter takes for each part of the primitive, for the simulated robot clock. With the
/// defaults a typical action takes about 30 s, as in the paper (500+ hours for ~60K actions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RobotTiming {
    /// The robot clock at creation, nanoseconds since the Unix epoch (default 2016-09-01 UTC).
    pub start_unix_ns: i64,
    /// Speed of the arm's end effector, metres per second.
    pub arm_speed_m_s: f64,
    /// Where the arm waits between actions, out of the camera's view, table frame, metres.
    pub home_m: [f64; 3],
    /// Height above the pick point the arm approaches to before descending, metres.
    pub approach_height_m: f64,
    /// Capturing the image, segmenting the rope and choosing the action, seconds.
    pub perception_s: f64,
    /// Closing the gripper, seconds.
    pub grasp_s: f64,
    /// Opening the gripper, seconds.
    pub release_s: f64,
    /// Waiting for the camera's next frame once the arm is home and the rope at rest, seconds.
    pub capture_s: f64,
}

impl Default for RobotTiming {
    fn default() -> Self {
        Self {
            start_unix_ns: 1_472_688_000_000_000_000,
            arm_speed_m_s: 0.08,
            home_m: [0.0, -0.6, 0.35],
            approach_height_m: 0.10,
            perception_s: 4.0,
            grasp_s: 2.0,
            release_s: 1.0,
            capture_s: 1.0,
        }
    }
}

impl SimConfig {
    /// The paper's setup for one rope on one table, every other value at its default.
    pub fn preset(rope: RopePreset, table: TablePreset) -> Self {
        Self {
            rope: RopeConfig::preset(rope),
            table: TableConfig::preset(table),
            ..Self::default()
        }
    }

    /// The camera's image size.
    pub fn image_size(&self) -> ImageSize {
        ImageSize::new(self.camera.width_px, self.camera.height_px)
    }

    /// The top-down camera's calibration. A config that fails [`SimConfig::validate`] gets the
    /// calibration of its size and extent clamped into range (a world is never built from one).
    pub fn calibration(&self) -> CameraCalibration {
        self.try_calibration()
            .unwrap_or_else(|_| sanitised_calibration(&self.camera))
    }

    /// The calibration, or why the camera config cannot produce one.
    pub fn try_calibration(&self) -> Result<CameraCalibration, SimError> {
        CameraCalibration::top_down(self.image_size(), self.camera.table_width_m)
            .map_err(|e| SimError::InvalidConfig(format!("camera: {e}")))
    }

    /// Checks every value against its physical range.
    pub fn validate(&self) -> Result<(), SimError> {
        validate_rope(&self.rope)?;
        validate_table(&self.table)?;
        validate_camera(&self.camera)?;
        validate_physics(&self.physics)?;
        validate_timing(&self.timing)?;
        self.try_calibration()?;
        if self.camera.height_m <= self.physics.lift_height_m + 0.1 {
            return Err(invalid(
                "camera.height_m",
                self.camera.height_m,
                "well above the lift height",
            ));
        }
        Ok(())
    }
}

fn sanitised_calibration(camera: &CameraConfig) -> CameraCalibration {
    let size = ImageSize::new(camera.width_px.clamp(8, 8192), camera.height_px.clamp(8, 8192));
    let extent = camera.table_width_m;
    let extent = if extent.is_finite() && (1e-3..=1e3).contains(&extent) {
        extent
    } else {
        1.0
    };
    match CameraCalibration::top_down(size, extent) {
        Ok(c) => c,
        // A top-down camera with a size and extent in these ranges always inverts (its
        // determinant is −(width/extent)²), so this arm is never taken.
        #[allow(clippy::panic)]
        Err(e) => panic!("top-down calibration of {size} over {extent} m failed: {e}"),
    }
}

fn invalid(field: &str, value: impl std::fmt::Display, expected: &str) -> SimError {
    SimError::InvalidConfig(format!("{field} = {value} must be {expected}"))
}

fn positive(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, v, "positive and finite"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, v, "non-negative and finite"))
    }
}

fn unit_interval(field: &str, v: f64) -> Result<(), SimError> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, v, "in [0, 1]"))
    }
}

fn validate_rope(r: &RopeConfig) -> Result<(), SimError> {
    positive("rope.length_m", r.length_m)?;
    positive("rope.radius_m", r.radius_m)?;
    positive("rope.mass_kg", r.mass_kg)?;
    non_negative("rope.bending_stiffness_nm_per_rad", r.bending_stiffness_nm_per_rad)?;
    non_negative("rope.bending_damping_nms_per_rad", r.bending_damping_nms_per_rad)?;
    non_negative("rope.linear_damping_per_s", r.linear_damping_per_s)?;
    non_negative("rope.angular_damping_per_s", r.angular_damping_per_s)?;
    non_negative("rope.friction", r.friction)?;
    unit_interval("rope.restitution", r.restitution)?;
    non_negative("rope.initial_bend_std_rad", r.initial_bend_std_rad)?;
    if !(3..=1000).contains(&r.segments) {
        return Err(invalid("rope.segments", r.segments, "between 3 and 1000"));
    }
    // Segments two apart must not overlap when the rope is straight, or the rope would push
    // itself apart; and the rope must be thinner than a segment is long to bend at all.
    if r.segment_length_m() < 1.2 * r.radius_m {
        return Err(invalid(
            "rope.segments",
            r.segments,
            "few enough that each segment is at least 1.2 radii long (use fewer segments or a thinner rope)",
        ));
    }
    Ok(())
}

fn validate_table(t: &TableConfig) -> Result<(), SimError> {
    positive("table.half_extent_m", t.half_extent_m)?;
    non_negative("table.friction", t.friction)?;
    unit_interval("table.restitution", t.restitution)?;
    let c = &t.clamp;
    for (field, v) in [
        ("table.clamp.x_m", c.x_m),
        ("table.clamp.y_m", c.y_m),
        ("table.clamp.direction_rad", c.direction_rad),
    ] {
        if !v.is_finite() {
            return Err(invalid(field, v, "finite"));
        }
    }
    positive("table.clamp.length_m", c.length_m)?;
    positive("table.clamp.width_m", c.width_m)?;
    positive("table.clamp.height_m", c.height_m)?;
    if c.x_m.abs().max(c.y_m.abs()) >= t.half_extent_m {
        return Err(invalid(
            "table.clamp",
            format!("({}, {})", c.x_m, c.y_m),
            "on the table",
        ));
    }
    Ok(())
}

fn validate_camera(c: &CameraConfig) -> Result<(), SimError> {
    for (field, v) in [("camera.width_px", c.width_px), ("camera.height_px", c.height_px)] {
        if !(8..=8192).contains(&v) {
            return Err(invalid(field, v, "between 8 and 8192"));
        }
    }
    positive("camera.table_width_m", c.table_width_m)?;
    positive("camera.height_m", c.height_m)?;
    unit_interval("camera.ambient", c.ambient)?;
    unit_interval("camera.shadow_strength", c.shadow_strength)?;
    let [x, y, z] = c.light_direction;
    if !(x.is_finite() && y.is_finite() && z.is_finite() && z > 0.0) {
        return Err(invalid(
            "camera.light_direction",
            format!("{:?}", c.light_direction),
            "finite with z > 0",
        ));
    }
    Ok(())
}

fn validate_physics(p: &PhysicsConfig) -> Result<(), SimError> {
    positive("physics.timestep_s", p.timestep_s)?;
    non_negative("physics.gravity_m_s2", p.gravity_m_s2)?;
    positive("physics.length_unit_m", p.length_unit_m)?;
    positive("physics.gripper_speed_m_s", p.gripper_speed_m_s)?;
    positive("physics.lift_height_m", p.lift_height_m)?;
    non_negative("physics.gripper_reach_m", p.gripper_reach_m)?;
    positive("physics.grip_slip_m", p.grip_slip_m)?;
    positive("physics.settle_speed_m_s", p.settle_speed_m_s)?;
    positive("physics.settle_timeout_s", p.settle_timeout_s)?;
    positive("physics.max_speed_m_s", p.max_speed_m_s)?;
    if !(p.reset_pull_fraction.is_finite() && p.reset_pull_fraction > 0.0 && p.reset_pull_fraction < 1.0) {
        return Err(invalid(
            "physics.reset_pull_fraction",
            p.reset_pull_fraction,
            "in (0, 1)",
        ));
    }
    positive("physics.max_table_penetration_m", p.max_table_penetration_m)?;
    positive("physics.max_joint_gap_fraction", p.max_joint_gap_fraction)?;
    if p.timestep_s > 0.1 {
        return Err(invalid("physics.timestep_s", p.timestep_s, "at most 0.1 s"));
    }
    for (field, v) in [
        ("physics.solver_iterations", p.solver_iterations),
        ("physics.internal_pgs_iterations", p.internal_pgs_iterations),
    ] {
        if !(1..=100).contains(&v) {
            return Err(invalid(field, v, "between 1 and 100"));
        }
    }
    Ok(())
}

fn validate_timing(t: &RobotTiming) -> Result<(), SimError> {
    positive("timing.arm_speed_m_s", t.arm_speed_m_s)?;
    non_negative("timing.approach_height_m", t.approach_height_m)?;
    non_negative("timing.perception_s", t.perception_s)?;
    non_negative("timing.grasp_s", t.grasp_s)?;
    non_negative("timing.release_s", t.release_s)?;
    non_negative("timing.capture_s", t.capture_s)?;
    if t.home_m.iter().any(|v| !v.is_finite()) {
        return Err(invalid("timing.home_m", format!("{:?}", t.home_m), "finite"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_presets_are_valid() {
        for rope in [RopePreset::Red, RopePreset::WhiteJute, RopePreset::BlackCotton] {
            for table in [TablePreset::Green, TablePreset::White] {
                SimConfig::preset(rope, table).validate().unwrap();
            }
        }
        assert_eq!(
            SimConfig::default(),
            SimConfig::preset(RopePreset::Red, TablePreset::Green)
        );
    }

    #[test]
    fn presets_parse_and_serialise_in_snake_case() {
        assert_eq!("white_jute".parse::<RopePreset>().unwrap(), RopePreset::WhiteJute);
        assert_eq!("black_cotton".parse::<RopePreset>().unwrap(), RopePreset::BlackCotton);
        assert_eq!("white".parse::<TablePreset>().unwrap(), TablePreset::White);
        assert!("blue".parse::<TablePreset>().is_err());
        assert_eq!(serde_json::to_string(&RopePreset::WhiteJute).unwrap(), "\"white_jute\"");
        assert_eq!(serde_json::to_string(&TablePreset::Green).unwrap(), "\"green\"");
    }

    #[test]
    fn presets_order_stiffness_and_thickness_as_the_paper_says() {
        let red = RopeConfig::preset(RopePreset::Red);
        let jute = RopeConfig::preset(RopePreset::WhiteJute);
        let cotton = RopeConfig::preset(RopePreset::BlackCotton);
        assert!(jute.bending_stiffness_nm_per_rad > red.bending_stiffness_nm_per_rad);
        assert!(cotton.bending_stiffness_nm_per_rad < red.bending_stiffness_nm_per_rad);
        assert!(cotton.radius_m < red.radius_m);
    }

    #[test]
    fn partial_json_fills_in_defaults_and_round_trips() {
        let c: SimConfig = serde_json::from_str(r#"{"rope": {"segments": 20}, "camera": {"width_px": 64}}"#).unwrap();
        assert_eq!(c.rope.segments, 20);
        assert_eq!(c.rope.radius_m, RopeConfig::default().radius_m);
        assert_eq!(c.image_size(), ImageSize::new(64, 240));
        let back: SimConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn bad_values_are_named_in_the_error() {
        let mut c = SimConfig::default();
        c.rope.radius_m = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("rope.radius_m"), "{e}");
        let mut c = SimConfig::default();
        c.rope.segments = 2000;
        assert!(c.validate().unwrap_err().to_string().contains("rope.segments"));
        let mut c = SimConfig::default();
        c.camera.light_direction = [0.0, 0.0, -1.0];
        assert!(c.validate().is_err());
        let mut c = SimConfig::default();
        c.physics.timestep_s = f64::NAN;
        assert!(c.validate().is_err());
    }
}
