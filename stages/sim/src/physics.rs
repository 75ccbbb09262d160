//! The rapier3d world of the rope: table, clamped rope of jointed capsules, kinematic gripper.
//!
//! Model choices. Impulse spherical joints at 60 Hz with 4 solver × 4 internal PGS iterations:
//! more PGS iterations keep the chain from stretching under the gripper's pull better than smaller
//! steps (DESIGN.md); contacts between jointed neighbours are off (their caps overlap by
//! construction). DESIGN.md measured a multibody chain ~150× slower for this kind of rope (not
//! re-measured here), so impulse joints it is; the stretch that remains is bounded by the
//! stability check. The gripper is a kinematic body without a collider that holds the rope through
//! an impulse fixed joint, and lets go when the rope is pulled taut against the clamp (the real
//! rope slips out of the jaws). The clamp holds the first segment as a fixed body.
//!
//! Measured with `cargo bench -p ropeline-sim` (release, 2 cores, default 30-segment rope): ~5,800
//! physics steps/s, ~54 steps and ~9 ms per action, against ~19,700 steps/s for a bare rapier
//! world of 30 free capsules on the same table (the joints, motors and rope-on-rope contacts cost
//! about 3×). Over 1,000 random actions the largest neighbour distance stays within 4% of a
//! segment and no segment sinks more than 0.2 mm into the table.

use rapier3d::prelude::*;

use crate::config::SimConfig;
use crate::render::Capsule;

/// How the rope is connected: which rapier handles are which.
pub(crate) struct RopePhysics {
    world: PhysicsWorld,
    segments: Vec<RigidBodyHandle>,
    gripper: RigidBodyHandle,
    grip: Option<Grip>,
    /// Half a segment's length between its joints, metres.
    half_length: f32,
    radius: f32,
    /// Whether any step so far produced non-finite state (rapier quarantines such bodies).
    saw_non_finite: bool,
    steps: u64,
}

/// An exact copy of the world: bodies, joints, contacts (with their warm-start impulses) and the
/// broad phase are cloned, the pipelines (scratch buffers only) are made fresh. A planner can then
/// try an action on the copy and get what the original would do, step for step.
impl Clone for RopePhysics {
    fn clone(&self) -> Self {
        let w = &self.world;
        let world = PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            physics_pipeline: PhysicsPipeline::new(),
            collision_pipeline: CollisionPipeline::new(),
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ccd_solver: CCDSolver::new(),
        };
        Self {
            world,
            segments: self.segments.clone(),
            gripper: self.gripper,
            grip: self.grip.clone(),
            half_length: self.half_length,
            radius: self.radius,
            saw_non_finite: self.saw_non_finite,
            steps: self.steps,
        }
    }
}

/// The gripper holding a segment.
#[derive(Clone)]
struct Grip {
    segment: usize,
    joint: ImpulseJointHandle,
    /// The held point in the segment's own frame.
    local_point: Vector,
}

impl RopePhysics {
    /// A world with the rope's segments at `poses` (clamped segment first). The first pose is
    /// the clamped segment's and becomes a fixed body.
    pub fn build(config: &SimConfig, poses: &[Pose]) -> Self {
        let rope = &config.rope;
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -config.physics.gravity_m_s2 as f32);
        configure_solver(&mut world.integration_parameters, config);
        insert_table(&mut world, config);
        let half_length = (rope.segment_length_m() / 2.0) as f32;
        let radius = rope.radius_m as f32;
        let segments: Vec<_> = poses
            .iter()
            .enumerate()
            .map(|(i, pose)| insert_segment(&mut world, config, *pose, i == 0))
            .collect();
        for pair in segments.windows(2) {
            world
                .impulse_joints
                .insert(pair[0], pair[1], bending_joint(config, half_length), true);
        }
        let home = config.timing.home_m.map(|v| v as f32);
        let gripper = world
            .bodies
            .insert(RigidBodyBuilder::kinematic_position_based().translation(Vector::new(home[0], home[1], home[2])));
        Self {
            world,
            segments,
            gripper,
            grip: None,
            half_length,
            radius,
            saw_non_finite: false,
            steps: 0,
        }
    }

    pub fn step(&mut self) {
        self.world.step();
        self.steps += 1;
        if !self.world.quarantine().is_empty() {
            self.saw_non_finite = true;
        }
    }

    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// Pose of segment `i` (its centre, with its axis along the local +x).
    pub fn segment_pose(&self, i: usize) -> Pose {
        self.segments
            .get(i)
            .and_then(|&h| self.world.bodies.get(h))
            .map_or(Pose::IDENTITY, |b| *b.position())
    }

    pub fn segment_poses(&self) -> Vec<Pose> {
        (0..self.segments.len()).map(|i| self.segment_pose(i)).collect()
    }

    /// The two end points of segment `i`'s axis.
    pub fn segment_ends(&self, i: usize) -> (Vector, Vector) {
        let pose = self.segment_pose(i);
        let h = self.half_length;
        (
            pose.transform_point(Vector::new(-h, 0.0, 0.0)),
            pose.transform_point(Vector::new(h, 0.0, 0.0)),
        )
    }

    pub fn capsules(&self) -> Vec<Capsule> {
        let r = f64::from(self.radius);
        (0..self.segments.len())
            .map(|i| {
                let (a, b) = self.segment_ends(i);
                Capsule {
                    a: to_f64(a),
                    b: to_f64(b),
                    radius: r,
                }
            })
            .collect()
    }

    /// Fastest linear speed of any rope segment, m/s (NaN if any is non-finite).
    pub fn max_speed(&self) -> f32 {
        let mut max = 0.0f32;
        for &h in &self.segments {
            let v = self.world.bodies.get(h).map_or(0.0, |b| b.linvel().length());
            if !v.is_finite() {
                return f32::NAN;
            }
            max = max.max(v);
        }
        max
    }

    pub fn gripper_position(&self) -> Vector {
        self.world
            .bodies
            .get(self.gripper)
            .map_or(Vector::ZERO, |b| b.translation())
    }

    pub fn grasped_segment(&self) -> Option<usize> {
        self.grip.as_ref().map(|g| g.segment)
    }

    /// Closes the jaws on segment `segment` at world point `point`: the gripper jumps there (the
    /// arm's approach is not simulated: it does not touch the rope) and welds itself to the rope.
    pub fn grasp(&mut self, segment: usize, point: Vector) {
        self.release();
        let Some(&handle) = self.segments.get(segment) else {
            return;
        };
        let seg_pose = self.segment_pose(segment);
        // The gripper takes the segment's orientation so the weld starts with no angular error.
        let gripper_pose = Pose::from_parts(point, seg_pose.rotation);
        if let Some(body) = self.world.bodies.get_mut(self.gripper) {
            body.set_position(gripper_pose, true);
            body.set_next_kinematic_position(gripper_pose);
        }
        let local_point = seg_pose.inverse_transform_point(point);
        let weld = FixedJointBuilder::new()
            .local_frame1(Pose::IDENTITY)
            .local_frame2(Pose::from_translation(local_point))
            .contacts_enabled(false);
        let joint = self.world.impulse_joints.insert(self.gripper, handle, weld, true);
        self.grip = Some(Grip {
            segment,
            joint,
            local_point,
        });
    }

    /// Opens the jaws.
    pub fn release(&mut self) {
        if let Some(grip) = self.grip.take() {
            self.world.impulse_joints.remove(grip.joint, true);
        }
    }

    /// Where the gripper will be after the next step.
    pub fn move_gripper_to(&mut self, target: Vector) {
        if let Some(body) = self.world.bodies.get_mut(self.gripper) {
            body.set_next_kinematic_translation(target);
        }
    }

    /// Puts the gripper somewhere at once (it has no collider, so nothing is disturbed).
    pub fn place_gripper(&mut self, target: Vector) {
        if let Some(body) = self.world.bodies.get_mut(self.gripper) {
            body.set_translation(target, false);
            body.set_next_kinematic_translation(target);
        }
    }

    /// How far the held point of the rope lags behind the gripper, metres (0 when not holding).
    pub fn grip_lag(&self) -> f32 {
        let Some(grip) = &self.grip else { return 0.0 };
        let held = self.segment_pose(grip.segment).transform_point(grip.local_point);
        held.distance(self.gripper_position())
    }

    /// Why the rope is no longer physical, if it is not.
    pub fn instability(&self, config: &SimConfig) -> Option<String> {
        if self.saw_non_finite {
            return Some("a rope segment's pose or velocity became NaN or infinite".into());
        }
        let limits = &config.physics;
        let speed = self.max_speed();
        if !speed.is_finite() {
            return Some("a rope segment's velocity became NaN or infinite".into());
        }
        if f64::from(speed) > limits.max_speed_m_s {
            return Some(format!(
                "the rope exploded: a segment moves at {speed:.2} m/s after settling"
            ));
        }
        self.broken_geometry(config)
    }

    fn broken_geometry(&self, config: &SimConfig) -> Option<String> {
        let clamp = Vector::new(config.table.clamp.x_m as f32, config.table.clamp.y_m as f32, 0.0);
        let reach = (config.rope.length_m + 0.1) as f32;
        let max_gap = (config.physics.max_joint_gap_fraction * config.rope.segment_length_m()) as f32;
        let max_sink = config.physics.max_table_penetration_m as f32;
        let mut previous_end: Option<Vector> = None;
        for i in 0..self.segments.len() {
            let (a, b) = self.segment_ends(i);
            if !(a.is_finite() && b.is_finite()) {
                return Some(format!("segment {i}'s position became NaN or infinite"));
            }
            if a.distance(clamp).max(b.distance(clamp)) > reach {
                return Some(format!(
                    "the rope exploded: segment {i} is further from the clamp than the rope is long"
                ));
            }
            let lowest = a.z.min(b.z) - self.radius;
            if lowest < -max_sink {
                return Some(format!(
                    "segment {i} tunnelled {:.1} mm into the table",
                    -lowest * 1000.0
                ));
            }
            if let Some(end) = previous_end {
                let gap = end.distance(a);
                if gap > max_gap {
                    return Some(format!(
                        "the rope came apart: joint {} stretched to {:.1} mm",
                        i - 1,
                        gap * 1000.0
                    ));
                }
            }
            previous_end = Some(b);
        }
        None
    }
}

fn configure_solver(p: &mut IntegrationParameters, config: &SimConfig) {
    let physics = &config.physics;
    p.dt = physics.timestep_s as f32;
    p.num_solver_iterations = physics.solver_iterations;
    p.num_internal_pgs_iterations = physics.internal_pgs_iterations;
    p.length_unit = physics.length_unit_m as f32;
}

fn insert_table(world: &mut PhysicsWorld, config: &SimConfig) {
    let half = config.table.half_extent_m as f32;
    let thickness = 0.05;
    let slab = world
        .bodies
        .insert(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -thickness)));
    let collider = ColliderBuilder::cuboid(half, half, thickness)
        .friction(config.table.friction as f32)
        .restitution(config.table.restitution as f32);
    world.colliders.insert_with_parent(collider, slab, &mut world.bodies);
}

fn insert_segment(world: &mut PhysicsWorld, config: &SimConfig, pose: Pose, clamped: bool) -> RigidBodyHandle {
    let rope = &config.rope;
    let builder = if clamped {
        RigidBodyBuilder::fixed()
    } else {
        RigidBodyBuilder::dynamic()
    };
    let body = builder
        .pose(pose)
        .linear_damping(rope.linear_damping_per_s as f32)
        .angular_damping(rope.angular_damping_per_s as f32)
        // Sleeping would freeze a resting rope the gripper then has to wake; the settle loop stops
        // stepping at rest anyway.
        .can_sleep(false);
    let handle = world.bodies.insert(body);
    let collider = ColliderBuilder::capsule_x((rope.segment_length_m() / 2.0) as f32, rope.radius_m as f32)
        .mass((rope.mass_kg / rope.segments as f64) as f32)
        .friction(rope.friction as f32)
        .restitution(rope.restitution as f32);
    world.colliders.insert_with_parent(collider, handle, &mut world.bodies);
    handle
}

/// A ball joint between consecutive segments with an angular spring-damper toward straight.
fn bending_joint(config: &SimConfig, half_length: f32) -> SphericalJoint {
    let k = config.rope.bending_stiffness_nm_per_rad as f32;
    let c = config.rope.bending_damping_nms_per_rad as f32;
    let mut joint = SphericalJointBuilder::new()
        .local_anchor1(Vector::new(half_length, 0.0, 0.0))
        .local_anchor2(Vector::new(-half_length, 0.0, 0.0))
        .contacts_enabled(false);
    for axis in [JointAxis::AngX, JointAxis::AngY, JointAxis::AngZ] {
        joint = joint
            .motor_model(axis, MotorModel::ForceBased)
            .motor_position(axis, 0.0, k, c);
    }
    joint.build()
}

pub(crate) fn to_f64(v: Vector) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}
