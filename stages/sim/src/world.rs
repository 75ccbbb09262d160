//! The rope world: the paper's pick-and-place primitive and reset action on the rapier rope, with
//! a simulated robot clock and self-recovery from unstable physics.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::Vector;
use ropeline_schemas::{Action, CameraCalibration, ImageSize, TablePoint};

use crate::config::SimConfig;
use crate::error::SimError;
use crate::physics::RopePhysics;
use crate::render::{RenderedFrame, Renderer};
use crate::shape;
use crate::state::{ActionOutcome, GripperState, ResetOutcome, RopeState, SegmentPose};

/// Steps the gripper holds still at the drop point before letting go, so the hanging rope calms.
const HOLD_STEPS: u32 = 3;
/// Consecutive slow steps that count as "at rest" (one slow step can be a bounce's turning point).
const QUIET_STEPS: u32 = 3;

/// A simulated rope on a table, a robot arm acting on it, and a camera looking down at it.
///
/// A clone is an exact copy (physics included): the same actions on the original and the clone
/// give the same states, so a planner can look ahead on a clone (see
/// `ropeline_eval::demonstrator::knot_planner`).
#[derive(Clone)]
pub struct RopeWorld {
    config: SimConfig,
    calibration: CameraCalibration,
    renderer: Renderer,
    physics: RopePhysics,
    clock_ns: i64,
    /// Steps taken by physics worlds replaced since creation (a recovery rebuilds the world).
    earlier_steps: u64,
}

/// Where the gripper will close on the rope.
#[derive(Debug, Clone, Copy)]
struct GraspTarget {
    segment: usize,
    point: Vector,
}

/// Robot time spent, accumulated in seconds and converted to the clock's nanoseconds once.
#[derive(Default)]
struct Elapsed {
    seconds: f64,
}

impl Elapsed {
    fn add(&mut self, s: f64) {
        self.seconds += s;
    }

    fn as_ns(&self) -> i64 {
        let ns = (self.seconds * 1e9).round();
        if ns.is_finite() {
            ns.clamp(0.0, i64::MAX as f64) as i64
        } else {
            0
        }
    }
}

impl RopeWorld {
    /// A world with the rope in a shape drawn from `seed` (straight if
    /// `rope.initial_bend_std_rad` is 0), at rest, the arm at home.
    pub fn new(config: SimConfig, seed: u64) -> Result<Self, SimError> {
        config.validate()?;
        let calibration = config.try_calibration()?;
        let renderer = Renderer::new(&config);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let physics = RopePhysics::build(&config, &shape::random_poses(&config, &mut rng));
        let clock_ns = config.timing.start_unix_ns;
        let mut world = Self {
            config,
            calibration,
            renderer,
            physics,
            clock_ns,
            earlier_steps: 0,
        };
        world.settle();
        if let Some(reason) = world.physics.instability(&world.config) {
            tracing::warn!(%reason, seed, "initial rope shape was unstable; starting straight");
            world.rebuild_straight();
        }
        Ok(world)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn calibration(&self) -> &CameraCalibration {
        &self.calibration
    }

    pub fn image_size(&self) -> ImageSize {
        self.calibration.image
    }

    /// The robot clock, nanoseconds since the Unix epoch.
    pub fn robot_time_ns(&self) -> i64 {
        self.clock_ns
    }

    /// Lets robot time pass with the robot idle (negative durations are ignored: the clock never
    /// runs backwards).
    pub fn advance_idle(&mut self, ns: i64) {
        self.clock_ns = self.clock_ns.saturating_add(ns.max(0));
    }

    /// Total physics steps since creation.
    pub fn physics_steps(&self) -> u64 {
        self.earlier_steps + self.physics.steps()
    }

    /// The paper's primitive: grasp the rope under the pick pixel, lift 5 cm, move to 5 cm above
    /// the drop point (pick + length · (cos θ, sin θ) on the table), release, wait until the rope is
    /// at rest. A pick that misses the rope (or lands only on the clamped segment) lifts nothing
    /// but costs the same robot time. The drop point may lie off the image.
    ///
    /// An unstable simulation resets the rope straight and returns [`SimError::Unstable`]; the
    /// world is usable again at once.
    pub fn execute(&mut self, action: &Action) -> Result<ActionOutcome, SimError> {
        let started_at_ns = self.clock_ns;
        let steps_before = self.physics_steps();
        let pick = self.calibration.to_table(action.pick());
        let drop = pick.displaced(action.theta(), action.length_m());
        let target = self.find_grasp(pick);
        let rest_height = self.config.rope.radius_m as f32;
        let grasp_point = target.map_or(table_vector(pick, rest_height), |t| t.point);
        let lift = self.config.physics.lift_height_m as f32;
        let lifted = grasp_point + Vector::new(0.0, 0.0, lift);
        let over_drop = table_vector(drop, lifted.z);

        let mut elapsed = Elapsed::default();
        elapsed.add(self.config.timing.perception_s);
        elapsed.add(self.approach_s(grasp_point));
        let slipped = match target {
            Some(t) => self.carry(t, &[lifted, over_drop]),
            None => false,
        };
        elapsed.add(self.travel_s(&[grasp_point, lifted, over_drop]) + self.config.timing.release_s);
        let settled = self.finish(over_drop, &mut elapsed);
        self.clock_ns = self.clock_ns.saturating_add(elapsed.as_ns());
        let physics_steps = u32::try_from(self.physics_steps() - steps_before).unwrap_or(u32::MAX);
        self.check_stability()?;
        Ok(ActionOutcome {
            grasped_segment: target.map(|t| t.segment),
            settled,
            started_at_ns,
            settled_at_ns: self.clock_ns,
            physics_steps,
            slipped,
        })
    }

    /// The paper's reset: grasp the rope's free end, drag it along a fixed path until the rope lies
    /// straight out of the clamp along the clamp's direction, put it down, wait until it is at rest.
    pub fn reset(&mut self) -> Result<ResetOutcome, SimError> {
        let started_at_ns = self.clock_ns;
        let steps_before = self.physics_steps();
        let free_end = self.physics.segment_count() - 1;
        let end_point = self.physics.segment_pose(free_end).translation;
        let lift = self.config.physics.lift_height_m as f32;
        let lifted = end_point + Vector::new(0.0, 0.0, lift);
        let straight = self.straight_free_end();
        let pulled = Vector::new(straight.x, straight.y, lifted.z.max(straight.z + lift));
        let put_down = Vector::new(straight.x, straight.y, self.config.rope.radius_m as f32);
        let path = [lifted, pulled, put_down];

        let mut elapsed = Elapsed::default();
        elapsed.add(self.config.timing.perception_s);
        elapsed.add(self.approach_s(end_point));
        self.carry(
            GraspTarget {
                segment: free_end,
                point: end_point,
            },
            &path,
        );
        elapsed.add(self.travel_s(&[end_point, lifted, pulled, put_down]) + self.config.timing.release_s);
        self.finish(put_down, &mut elapsed);
        self.clock_ns = self.clock_ns.saturating_add(elapsed.as_ns());
        let physics_steps = u32::try_from(self.physics_steps() - steps_before).unwrap_or(u32::MAX);
        self.check_stability()?;
        Ok(ResetOutcome {
            started_at_ns,
            settled_at_ns: self.clock_ns,
            physics_steps,
        })
    }

    /// Pulls the rope's free end `distance_m` straight away from the clamp: the gripper closes on
    /// the free end itself (whatever lies over it) and drags it at its own height, without lifting
    /// it, along the table-plane direction from the clamped segment to the free end at the
    /// gripper's speed, lets go, and waits until the rope is at rest. Not lifting matters: an end
    /// resting inside a loop, lifted, would be threaded through the loop by the lift; dragged, it
    /// slides out from under whatever lies on it. A knot jams under this pull; a tangle slides
    /// apart. The robot clock advances as for an action.
    pub fn pull_free_end(&mut self, distance_m: f64) -> Result<ActionOutcome, SimError> {
        let started_at_ns = self.clock_ns;
        let steps_before = self.physics_steps();
        let free_end = self.physics.segment_count() - 1;
        let end_point = self.physics.segment_pose(free_end).translation;
        let clamped = self.physics.segment_pose(0).translation;
        let away = Vector::new(end_point.x - clamped.x, end_point.y - clamped.y, 0.0);
        let direction = if away.length() > 1e-6 {
            away / away.length()
        } else {
            let theta = self.config.table.clamp.direction_rad as f32;
            Vector::new(theta.cos(), theta.sin(), 0.0)
        };
        let pulled = end_point + direction * distance_m.max(0.0) as f32;

        let mut elapsed = Elapsed::default();
        elapsed.add(self.approach_s(end_point));
        let slipped = self.carry(
            GraspTarget {
                segment: free_end,
                point: end_point,
            },
            &[pulled],
        );
        elapsed.add(self.travel_s(&[end_point, pulled]) + self.config.timing.release_s);
        let settled = self.finish(pulled, &mut elapsed);
        self.clock_ns = self.clock_ns.saturating_add(elapsed.as_ns());
        let physics_steps = u32::try_from(self.physics_steps() - steps_before).unwrap_or(u32::MAX);
        self.check_stability()?;
        Ok(ActionOutcome {
            grasped_segment: Some(free_end),
            settled,
            started_at_ns,
            settled_at_ns: self.clock_ns,
            physics_steps,
            slipped,
        })
    }

    /// Draws the camera's view of the current state.
    pub fn render(&self) -> RenderedFrame {
        self.renderer.render(&self.physics.capsules())
    }

    /// The renderer, to draw rope states other than the current one (goal images, for instance).
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The rope's true state.
    pub fn rope_state(&self) -> RopeState {
        let segments = self
            .physics
            .segment_poses()
            .iter()
            .map(|p| {
                let q = p.rotation;
                SegmentPose {
                    x: f64::from(p.translation.x),
                    y: f64::from(p.translation.y),
                    z: f64::from(p.translation.z),
                    orientation: Some([q.x, q.y, q.z, q.w].map(f64::from)),
                }
            })
            .collect();
        RopeState {
            segments,
            radius_m: self.config.rope.radius_m,
            segment_length_m: self.config.rope.segment_length_m(),
        }
    }

    /// Places the rope as `state` says (its first segment must be at the clamp) and lets it settle.
    /// The robot clock does not advance: this stands in for a person arranging the rope.
    pub fn set_rope_state(&mut self, state: &RopeState) -> Result<(), SimError> {
        let poses = shape::poses_from_state(&self.config, state)?;
        self.replace_physics(RopePhysics::build(&self.config, &poses));
        self.settle();
        self.check_stability()
    }

    pub fn gripper(&self) -> GripperState {
        let p = self.physics.gripper_position();
        let grasped_segment = self.physics.grasped_segment();
        GripperState {
            x_m: f64::from(p.x),
            y_m: f64::from(p.y),
            z_m: f64::from(p.z),
            closed: grasped_segment.is_some(),
            grasped_segment,
        }
    }

    /// The topmost movable segment whose axis passes within the gripper's reach of `pick`: the
    /// jaws come down from above and close on the first strand they meet.
    fn find_grasp(&self, pick: TablePoint) -> Option<GraspTarget> {
        let reach = self.config.rope.radius_m + self.config.physics.gripper_reach_m;
        let p = (pick.x, pick.y);
        let mut best: Option<(GraspTarget, f64, f64)> = None;
        // Segment 0 is inside the clamp: it cannot be lifted.
        for segment in 1..self.physics.segment_count() {
            let (a, b) = self.physics.segment_ends(segment);
            let (t, distance) = closest_on_axis(p, a, b);
            if distance > reach {
                continue;
            }
            let point = a + (b - a) * t as f32;
            let height = f64::from(point.z);
            let better = best
                .as_ref()
                .is_none_or(|&(_, h, d)| height > h + 1e-4 || (height > h - 1e-4 && distance < d));
            if better {
                best = Some((GraspTarget { segment, point }, height, distance));
            }
        }
        best.map(|(target, _, _)| target)
    }

    /// Holds the rope at `target` and carries it along `path` at the simulated gripper speed, then
    /// lets go. Returns whether the rope slipped out of the jaws on the way.
    fn carry(&mut self, target: GraspTarget, path: &[Vector]) -> bool {
        self.physics.grasp(target.segment, target.point);
        let slipped = self.follow(path);
        if !slipped {
            for _ in 0..HOLD_STEPS {
                self.physics.step();
            }
        }
        self.physics.release();
        slipped
    }

    /// Moves the gripper through `path`, one physics step at a time.
    fn follow(&mut self, path: &[Vector]) -> bool {
        let physics = &self.config.physics;
        let step_length = (physics.gripper_speed_m_s * physics.timestep_s) as f32;
        let slip = physics.grip_slip_m as f32;
        let mut position = self.physics.gripper_position();
        for &waypoint in path {
            loop {
                let remaining = waypoint - position;
                let distance = remaining.length();
                if distance.is_nan() || distance <= 1e-6 {
                    break;
                }
                position = if distance <= step_length {
                    waypoint
                } else {
                    position + remaining * (step_length / distance)
                };
                self.physics.move_gripper_to(position);
                self.physics.step();
                if self.physics.grip_lag() > slip {
                    return true;
                }
            }
        }
        false
    }

    /// After release: the arm retreats home while the rope settles; the camera then takes its
    /// frame. Returns whether the rope came to rest.
    fn finish(&mut self, released_at: Vector, elapsed: &mut Elapsed) -> bool {
        let home = self.home();
        self.physics.place_gripper(home);
        let (settled, settle_s) = self.settle();
        let retreat_s = self.travel_s(&[released_at, home]);
        elapsed.add(retreat_s.max(settle_s) + self.config.timing.capture_s);
        settled
    }

    /// Steps until every segment is slower than the settle speed, or the timeout. Returns whether
    /// it came to rest and how long it took, in seconds.
    fn settle(&mut self) -> (bool, f64) {
        let physics = &self.config.physics;
        let dt = physics.timestep_s;
        let max_steps = (physics.settle_timeout_s / dt).ceil().max(1.0) as u32;
        let threshold = physics.settle_speed_m_s as f32;
        let mut quiet = 0;
        for step in 1..=max_steps {
            self.physics.step();
            let speed = self.physics.max_speed();
            if !speed.is_finite() {
                break;
            }
            quiet = if speed < threshold { quiet + 1 } else { 0 };
            if quiet >= QUIET_STEPS {
                return (true, f64::from(step) * dt);
            }
        }
        (false, physics.settle_timeout_s)
    }

    /// Robot time from home to above `grasp_point`, down to it, and closing the jaws.
    fn approach_s(&self, grasp_point: Vector) -> f64 {
        let above = grasp_point + Vector::new(0.0, 0.0, self.config.timing.approach_height_m as f32);
        self.travel_s(&[self.home(), above, grasp_point]) + self.config.timing.grasp_s
    }

    /// Robot time for the arm to move along a polyline.
    fn travel_s(&self, path: &[Vector]) -> f64 {
        let length: f32 = path.windows(2).map(|w| w[0].distance(w[1])).sum();
        f64::from(length) / self.config.timing.arm_speed_m_s
    }

    fn home(&self) -> Vector {
        let [x, y, z] = self.config.timing.home_m;
        Vector::new(x as f32, y as f32, z as f32)
    }

    /// Where the free end's segment centre lies once the reset has pulled the rope straight.
    fn straight_free_end(&self) -> Vector {
        let straight = shape::straight_poses(&self.config);
        let clamp = &self.config.table.clamp;
        let origin = Vector::new(clamp.x_m as f32, clamp.y_m as f32, self.config.rope.radius_m as f32);
        let end = straight.last().map_or(origin, |p| p.translation);
        origin + (end - origin) * self.config.physics.reset_pull_fraction as f32
    }

    /// Reports instability as an error after resetting the rope straight.
    fn check_stability(&mut self) -> Result<(), SimError> {
        let Some(reason) = self.physics.instability(&self.config) else {
            return Ok(());
        };
        tracing::warn!(%reason, "rope simulation unstable; resetting the rope straight");
        self.rebuild_straight();
        let recovered = self.physics.instability(&self.config).is_none();
        Err(SimError::Unstable { reason, recovered })
    }

    fn rebuild_straight(&mut self) {
        let physics = RopePhysics::build(&self.config, &shape::straight_poses(&self.config));
        self.replace_physics(physics);
        self.settle();
    }

    fn replace_physics(&mut self, physics: RopePhysics) {
        let old = std::mem::replace(&mut self.physics, physics);
        self.earlier_steps += old.steps();
    }
}

fn table_vector(p: TablePoint, z: f32) -> Vector {
    Vector::new(p.x as f32, p.y as f32, z)
}

/// Parameter along `a`–`b` of the point whose table projection is closest to `p`, and the
/// horizontal distance to it.
fn closest_on_axis(p: (f64, f64), a: Vector, b: Vector) -> (f64, f64) {
    let (ax, ay) = (f64::from(a.x), f64::from(a.y));
    let (dx, dy) = (f64::from(b.x) - ax, f64::from(b.y) - ay);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - ax) * dx + (p.1 - ay) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (t, (p.0 - ax - t * dx).hypot(p.1 - ay - t * dy))
}
