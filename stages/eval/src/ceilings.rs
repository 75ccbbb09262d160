//! The ceilings: what a perfect model would score under the same rules as the methods (the same
//! starts, the same number of steps, the same snapping, the same distances), so that a method's
//! number can be read as good or bad.
//!
//! - [`Oracle`]: the demonstrator's own planner, closed loop on the true state from each trial's
//!   start (the shape lookahead of [`plan_shape_step`], the knot planner of
//!   [`crate::knot_plan`]). The best any policy of these actions is known to do. On the knot it
//!   has the planner's budget ([`KnotPlanConfig::max_actions`]) rather than the demonstration's
//!   step count, and stops once the knot is tied.
//! - [`Replay`]: the demonstration's own actions, open loop (a model that predicts exactly what the
//!   demonstrator did, but cannot see that its start differs).
//! - [`DiscretisedReplay`]: the same actions encoded into the model's 20×20 / 36 / 10 classes and
//!   decoded the way a model's output is ([`ropeline_vision::on_rope`]), then snapped by the loop:
//!   a model whose classes are always right. Its parts apart (`discretised_pick`,
//!   `discretised_angle`, `discretised_length`: one component through its classes, the others as
//!   the demonstrator chose them) say which of the three discretisations costs what.
//!
//! This module does not run robots or score: the ceilings are [`Ceiling`]s and go through the same
//! [`imitate`](crate::imitate()) loop as the methods.

use ropeline_schemas::policy::PolicyError;
use ropeline_schemas::{Action, ActionGrid};
use ropeline_sim::RopeWorld;
use ropeline_vision::on_rope::{PickDecoding, decode};

use crate::demo::{DemoConfig, Demonstration, Shape, plan_shape_step};
use crate::imitate::{Ceiling, StepView};
use crate::knot_plan::{KnotPlanConfig, plan_next_action};

/// The ceilings' report names, in report order: the three every evaluation measures, then the
/// discretised replay's parts apart (asked for by name).
pub const CEILINGS: [&str; 6] = [
    "oracle",
    "replay",
    "discretised_replay",
    "discretised_pick",
    "discretised_angle",
    "discretised_length",
];

/// The demonstrator's planner, closed loop on the true state.
pub struct Oracle {
    /// The shape demonstrator's settings (its world must be the robot's).
    pub demo: DemoConfig,
    pub knot: KnotPlanConfig,
}

impl Ceiling for Oracle {
    fn name(&self) -> &str {
        "oracle"
    }

    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError> {
        let state = view.state.ok_or_else(|| {
            PolicyError::NoAction("the oracle plans on the true state, which only the simulator reports".into())
        })?;
        let fail = |what: &str, e: String| PolicyError::NoAction(format!("oracle {what}: {e}"));
        let mut world = RopeWorld::new(self.demo.sim.clone(), demo.seed).map_err(|e| fail("world", e.to_string()))?;
        world
            .set_rope_state(state)
            .map_err(|e| fail("setting the true state", e.to_string()))?;
        match demo.shape {
            Shape::OverhandKnot => {
                plan_next_action(&world, &self.knot).map_err(|e| fail("knot planner", e.to_string()))
            }
            Shape::L | Shape::S | Shape::W => {
                plan_shape_step(&world, &demo.target, &self.demo).map_err(|e| fail("shape planner", e.to_string()))
            }
            Shape::HandArrangedKnot => Err(PolicyError::NoAction(
                "the hand-arranged knot has no planner: no sequence of actions is known to reach it".into(),
            )),
        }
    }

    /// The knot planner's own budget on the knot (a perturbed start may need more actions than
    /// the demonstration took); the demonstration's steps elsewhere.
    fn steps(&self, demo: &Demonstration) -> usize {
        let shown = demo.images.len().saturating_sub(1);
        match demo.shape {
            Shape::OverhandKnot => shown.max(self.knot.max_actions),
            _ => shown,
        }
    }
}

/// The demonstration's own actions, open loop.
pub struct Replay;

impl Ceiling for Replay {
    fn name(&self) -> &str {
        "replay"
    }

    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError> {
        Ok(demo.actions.get(view.step).copied())
    }
}

/// Which components of an action go through the model's classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretised {
    /// Pick, direction and length: what a model whose classes are always right does.
    All,
    /// The pick cell only (decoded as the model's picks are).
    Pick,
    /// The direction bin only.
    Angle,
    /// The length bin only.
    Length,
}

impl Discretised {
    pub const ALL: [Self; 4] = [Self::All, Self::Pick, Self::Angle, Self::Length];

    /// The ceiling's report name.
    pub fn name(self) -> &'static str {
        match self {
            Self::All => "discretised_replay",
            Self::Pick => "discretised_pick",
            Self::Angle => "discretised_angle",
            Self::Length => "discretised_length",
        }
    }
}

/// The demonstration's own actions through the model's classes and decoding (all of them, or
/// one component).
pub struct DiscretisedReplay {
    pub decoding: PickDecoding,
    pub parts: Discretised,
}

impl Ceiling for DiscretisedReplay {
    fn name(&self) -> &str {
        self.parts.name()
    }

    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError> {
        let Some(action) = demo.actions.get(view.step) else {
            return Ok(None);
        };
        let grid = ActionGrid::new(view.current.size);
        let fail = |what: &str, e: ropeline_schemas::ActionError| {
            PolicyError::NoAction(format!("{what} the demonstration's action: {e}"))
        };
        let classes = grid.encode(action).map_err(|e| fail("encoding", e))?;
        let decoded = decode(&grid, &classes, view.mask, self.decoding);
        let (pick, theta, length) = match self.parts {
            Discretised::All => return Ok(Some(decoded)),
            Discretised::Pick => (decoded.pick(), action.theta(), action.length_m()),
            Discretised::Angle => (action.pick(), decoded.theta(), action.length_m()),
            Discretised::Length => (action.pick(), action.theta(), decoded.length_m()),
        };
        Action::new(view.current.size, pick, theta, length)
            .map(Some)
            .map_err(|e| fail("rebuilding", e))
    }
}

#[cfg(test)]
mod tests {
    use ropeline_schemas::policy::Observation;
    use ropeline_schemas::{ImageSize, PixelPoint};
    use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

    use super::*;

    const SIZE: ImageSize = ImageSize::new(240, 240);

    /// A red rope along row band 100..103 on the green table.
    fn image() -> Vec<u8> {
        (0..240u32 * 240)
            .flat_map(|i| {
                let (x, y) = (i % 240, i / 240);
                if (100..103).contains(&y) && (30..200).contains(&x) {
                    [200, 30, 25]
                } else {
                    [52, 128, 70]
                }
            })
            .collect()
    }

    fn demo(actions: Vec<Action>) -> Demonstration {
        Demonstration {
            id: "d".into(),
            shape: Shape::L,
            seed: 1,
            image_size: SIZE,
            images: vec![image(); actions.len() + 1],
            states: Vec::new(),
            actions,
            target: Vec::new(),
        }
    }

    #[test]
    fn replays_give_the_demonstrations_actions_then_stop() {
        let rgb = image();
        let mask = segment(
            &rgb,
            SIZE,
            &SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
        )
        .unwrap();
        let action = Action::new(SIZE, PixelPoint::new(70.3, 101.2), 1.0, 0.08).unwrap();
        let demo = demo(vec![action]);
        let view = |step| StepView {
            step,
            current: Observation::new(SIZE, &rgb).unwrap(),
            mask: &mask,
            state: None,
        };
        assert_eq!(Replay.act(&demo, &view(0)).unwrap(), Some(action));
        assert_eq!(Replay.act(&demo, &view(1)).unwrap(), None);
        // Through the classes: the pick moves to the rope pixel of its cell nearest the centre,
        // the direction and length to their bins' centres.
        let replay = |parts| DiscretisedReplay {
            decoding: PickDecoding::OnRope,
            parts,
        };
        let decoded = replay(Discretised::All).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(decoded.pick(), PixelPoint::new(65.5, 101.5));
        assert!((decoded.theta() - action.theta()).abs() < std::f64::consts::TAU / 36.0);
        assert!((decoded.length_m() - action.length_m()).abs() < 0.014 / 2.0 + 1e-9);
        assert!(decoded.theta() != action.theta() && decoded.length_m() != action.length_m());
        // Each part apart takes that component from the classes and keeps the others.
        let pick = replay(Discretised::Pick).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!((pick.pick(), pick.theta(), pick.length_m()), (decoded.pick(), action.theta(), action.length_m()));
        let angle = replay(Discretised::Angle).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!((angle.pick(), angle.theta(), angle.length_m()), (action.pick(), decoded.theta(), action.length_m()));
        let length = replay(Discretised::Length).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(
            (length.pick(), length.theta(), length.length_m()),
            (action.pick(), action.theta(), decoded.length_m())
        );
        assert_eq!(replay(Discretised::Length).act(&demo, &view(1)).unwrap(), None);
        let names: Vec<&str> = Discretised::ALL.iter().map(|d| d.name()).collect();
        assert!(names.iter().all(|n| CEILINGS.contains(n)), "{names:?}");
        let centre = DiscretisedReplay {
            decoding: PickDecoding::CellCentre,
            parts: Discretised::All,
        };
        assert_eq!(
            centre.act(&demo, &view(0)).unwrap().unwrap().pick(),
            PixelPoint::new(66.0, 102.0)
        );
        // The oracle refuses to act without the true state.
        let oracle = Oracle {
            demo: DemoConfig::default(),
            knot: KnotPlanConfig::default(),
        };
        assert!(oracle.act(&demo, &view(0)).is_err());
        assert_eq!(oracle.steps(&demo), 1);
    }
}
