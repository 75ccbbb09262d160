//! A scripted stand-in world for testing clients of the node without the physics: every action
//! takes 30 s of robot time and every reset 20 s; the image shows a red horizontal "rope" on a
//! green table whose row moves with each action. A pick whose x lies in [50, 51) px reports
//! unstable physics (recovered), and one whose x lies in [52, 53) px reports a grasp that slipped,
//! so clients can test those paths.

use ropeline_schemas::bus::GripperPose;
use ropeline_schemas::{Action, CalibrationError, CameraCalibration, ImageSize};

use crate::world::{ActionDone, ResetDone, World, WorldFailure, WorldFrame};

const SECOND: i64 = 1_000_000_000;

/// See the module documentation.
#[derive(Debug, Clone)]
pub struct ScriptedWorld {
    now: i64,
    calibration: CameraCalibration,
    row: u32,
}

impl ScriptedWorld {
    pub fn new(calibration: CameraCalibration) -> Self {
        Self {
            now: 0,
            row: calibration.image.height / 2,
            calibration,
        }
    }

    /// A top-down camera over 0.8 m of table.
    pub fn with_image(size: ImageSize) -> Result<Self, CalibrationError> {
        Ok(Self::new(CameraCalibration::top_down(size, 0.8)?))
    }
}

impl World for ScriptedWorld {
    fn calibration(&self) -> CameraCalibration {
        self.calibration.clone()
    }

    fn robot_time_ns(&self) -> i64 {
        self.now
    }

    fn execute(&mut self, action: &Action) -> Result<ActionDone, WorldFailure> {
        let started = self.now;
        self.now += 30 * SECOND;
        if (50.0..51.0).contains(&action.pick().x) {
            return Err(WorldFailure {
                reason: "rope exploded".into(),
                recovered: true,
            });
        }
        let height = self.calibration.image.height.max(1);
        self.row = (self.row + 1 + (action.length_m() * 100.0) as u32) % height;
        Ok(ActionDone {
            grasped_segment: Some(3),
            settled: true,
            started_at_ns: started,
            settled_at_ns: self.now,
            physics_steps: 170,
            slipped: (52.0..53.0).contains(&action.pick().x),
        })
    }

    fn reset(&mut self) -> Result<ResetDone, WorldFailure> {
        let started = self.now;
        self.now += 20 * SECOND;
        self.row = self.calibration.image.height / 2;
        Ok(ResetDone {
            started_at_ns: started,
            settled_at_ns: self.now,
            physics_steps: 100,
        })
    }

    fn render(&mut self) -> WorldFrame {
        let size = self.calibration.image;
        let (w, h) = (size.width as usize, size.height as usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            let on_rope = y.abs_diff(self.row as usize) <= 1;
            for _ in 0..w {
                rgb.extend_from_slice(if on_rope { &[200, 30, 25] } else { &[40, 140, 50] });
            }
        }
        WorldFrame {
            size,
            rgb,
            depth_m: vec![1.0; w * h],
        }
    }

    fn gripper(&self) -> GripperPose {
        GripperPose {
            x_m: 0.0,
            y_m: 0.0,
            z_m: 0.2,
            closed: false,
        }
    }
}
