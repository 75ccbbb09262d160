//! What the node needs from a world: the simulator implements it, and so could a real robot's
//! driver. Tests use a scripted world.

use ropeline_schemas::bus::GripperPose;
use ropeline_schemas::{Action, CameraCalibration, ImageSize};

/// A camera frame as the world renders it.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldFrame {
    pub size: ImageSize,
    /// `rgb8`, row-major.
    pub rgb: Vec<u8>,
    /// Metres from the camera, row-major.
    pub depth_m: Vec<f32>,
}

/// One finished pick-and-place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionDone {
    pub grasped_segment: Option<u32>,
    pub settled: bool,
    pub started_at_ns: i64,
    pub settled_at_ns: i64,
    pub physics_steps: u64,
    /// The rope slipped out of the jaws before the drop point, so it did not go where asked.
    pub slipped: bool,
}

/// One finished reset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResetDone {
    pub started_at_ns: i64,
    pub settled_at_ns: i64,
    pub physics_steps: u64,
}

/// The world failed (e.g. the physics went unstable) and has already reset itself if it could.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldFailure {
    pub reason: String,
    pub recovered: bool,
}

/// Why a world could not be placed in a given rope state.
#[derive(Debug, Clone, PartialEq)]
pub enum SetStateError {
    /// This world cannot do it at all (a real robot cannot teleport its rope).
    Unsupported,
    /// The state is not one this world can read or place (e.g. malformed JSON, wrong segments).
    Invalid(String),
    /// Placing it failed (e.g. the physics went unstable).
    Failed(WorldFailure),
}

/// A robot's world, driven by the node one call at a time.
pub trait World: Send {
    fn calibration(&self) -> CameraCalibration;
    fn robot_time_ns(&self) -> i64;
    fn execute(&mut self, action: &Action) -> Result<ActionDone, WorldFailure>;
    fn reset(&mut self) -> Result<ResetDone, WorldFailure>;
    /// Places the rope in a true state given as JSON (the simulator's `RopeState`), for a reset
    /// request that carries one. Only a simulator can; by default this is unsupported.
    fn reset_to_state(&mut self, state: &serde_json::Value) -> Result<ResetDone, SetStateError> {
        let _ = state;
        Err(SetStateError::Unsupported)
    }
    fn render(&mut self) -> WorldFrame;
    fn gripper(&self) -> GripperPose;
    /// The true rope state as JSON (the simulator's `RopeState`), for evaluation that needs what
    /// no camera shows (knot detection). Only a simulator knows it; by default `None`.
    fn true_state(&self) -> Option<serde_json::Value> {
        None
    }
}

#[cfg(feature = "sim")]
impl World for ropeline_sim::RopeWorld {
    fn calibration(&self) -> CameraCalibration {
        ropeline_sim::RopeWorld::calibration(self).clone()
    }

    fn robot_time_ns(&self) -> i64 {
        ropeline_sim::RopeWorld::robot_time_ns(self)
    }

    fn execute(&mut self, action: &Action) -> Result<ActionDone, WorldFailure> {
        let o = ropeline_sim::RopeWorld::execute(self, action).map_err(failure)?;
        Ok(ActionDone {
            grasped_segment: o.grasped_segment.map(|s| s as u32),
            settled: o.settled,
            started_at_ns: o.started_at_ns,
            settled_at_ns: o.settled_at_ns,
            physics_steps: u64::from(o.physics_steps),
            slipped: o.slipped,
        })
    }

    fn reset(&mut self) -> Result<ResetDone, WorldFailure> {
        let o = ropeline_sim::RopeWorld::reset(self).map_err(failure)?;
        Ok(ResetDone {
            started_at_ns: o.started_at_ns,
            settled_at_ns: o.settled_at_ns,
            physics_steps: u64::from(o.physics_steps),
        })
    }

    fn reset_to_state(&mut self, state: &serde_json::Value) -> Result<ResetDone, SetStateError> {
        let state: ropeline_sim::RopeState = serde_json::from_value(state.clone())
            .map_err(|e| SetStateError::Invalid(format!("rope_state is not a simulator RopeState: {e}")))?;
        let t = ropeline_sim::RopeWorld::robot_time_ns(self);
        let steps = ropeline_sim::RopeWorld::physics_steps(self);
        match ropeline_sim::RopeWorld::set_rope_state(self, &state) {
            Ok(()) => Ok(ResetDone {
                started_at_ns: t,
                settled_at_ns: ropeline_sim::RopeWorld::robot_time_ns(self),
                physics_steps: ropeline_sim::RopeWorld::physics_steps(self).saturating_sub(steps),
            }),
            Err(e @ ropeline_sim::SimError::Unstable { .. }) => Err(SetStateError::Failed(failure(e))),
            Err(e) => Err(SetStateError::Invalid(e.to_string())),
        }
    }

    fn render(&mut self) -> WorldFrame {
        let f = ropeline_sim::RopeWorld::render(self);
        WorldFrame {
            size: f.size,
            rgb: f.rgb,
            depth_m: f.depth_m,
        }
    }

    fn true_state(&self) -> Option<serde_json::Value> {
        serde_json::to_value(ropeline_sim::RopeWorld::rope_state(self)).ok()
    }

    fn gripper(&self) -> GripperPose {
        let g = ropeline_sim::RopeWorld::gripper(self);
        GripperPose {
            x_m: g.x_m,
            y_m: g.y_m,
            z_m: g.z_m,
            closed: g.closed,
        }
    }
}

#[cfg(feature = "sim")]
fn failure(e: ropeline_sim::SimError) -> WorldFailure {
    match e {
        ropeline_sim::SimError::Unstable { reason, recovered } => WorldFailure { reason, recovered },
        other => WorldFailure {
            reason: other.to_string(),
            recovered: false,
        },
    }
}
