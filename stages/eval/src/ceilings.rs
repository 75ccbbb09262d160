//! The ceilings: what a perfect model would score under the same rules as the methods (the same
//! starts, the same number of steps, the same snapping, the same distances), so that a method's
//! number can be read as good or bad.
//!
//! - [`Oracle`]: the demonstrator's own planner, closed loop on the true state from each trial's
//!   start (the shape lookahead of [`plan_shape_step`], the knot planner of
//!   [`crate::demonstrator::knot_planner`]). The best any policy of these actions is known to do. On the knot it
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
//! - [`DiscretisedOracle`]: the oracle's planner closed loop, its candidate actions each put
//!   through the model's classes and decoding (or other [`Classes`]) before they are tried: what
//!   a perfect model of that action space reaches when it looks again after every action, as
//!   the paper's method does. Discretised replay is the same space open loop.
//!
//! This module does not run robots or score: the ceilings are [`Ceiling`]s and go through the same
//! [`imitate`](crate::imitate()) loop as the methods.

use std::f64::consts::TAU;

use ropeline_schemas::action::{LENGTH_BINS, MAX_LENGTH_M, MIN_LENGTH_M, PICK_GRID, THETA_BINS};
use ropeline_schemas::policy::PolicyError;
use ropeline_schemas::{Action, ActionError, ActionGrid, ImageSize, PickRegion, PixelPoint};
use ropeline_sim::RopeWorld;
use ropeline_vision::RopeMask;
use ropeline_vision::on_rope::{PickDecoding, decode};

use crate::demonstrator::knot_planner::{KnotPlanConfig, plan_next_action, plan_next_action_within};
use crate::demonstrator::shapes::{plan_shape_step, plan_shape_step_within};
use crate::demonstrator::{DemoConfig, Demonstration, Shape};
use crate::imitate::{Ceiling, StepView};

/// The ceilings' report names, in report order: the three every evaluation measures, then the
/// discretised replay's parts apart (asked for by name). Any discretised one may also be asked for
/// through other classes, `NAME@C/T/L` ([`DiscretisedReplay::parse`]).
pub const CEILINGS: [&str; 7] = [
    "oracle",
    "replay",
    "discretised_replay",
    "discretised_oracle",
    "discretised_pick",
    "discretised_angle",
    "discretised_length",
];

/// The demonstrator's planner, closed loop on the true state.
#[derive(Debug, Clone)]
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

/// Action classes other than the model's, to measure what they would buy before a model is built
/// for them: `cells`×`cells` pick cells over the image, `theta_bins` directions over a turn,
/// `length_bins` lengths over the action's range, decoded as the model's are (the pick at the
/// cell's rope pixel nearest its centre, or at the centre; the bins at their centres).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Classes {
    pub cells: u32,
    pub theta_bins: u32,
    pub length_bins: u32,
}

impl Classes {
    /// The model's classes (`ActionGrid`).
    pub const MODEL: Self = Self {
        cells: PICK_GRID,
        theta_bins: THETA_BINS,
        length_bins: LENGTH_BINS,
    };

    /// Past a few thousand, a cell is far under a pixel and a bin far under a degree: a larger
    /// count is taken for a typo and refused.
    const MAX: u32 = 4096;

    /// `"C/T/L"` (e.g. `40/72/10`); `None` unless all three are whole numbers in 1..=4096.
    pub fn parse(text: &str) -> Option<Self> {
        let mut parts = text
            .split('/')
            .map(|p| p.parse::<u32>().ok().filter(|n| (1..=Self::MAX).contains(n)));
        let classes = Self {
            cells: parts.next()??,
            theta_bins: parts.next()??,
            length_bins: parts.next()??,
        };
        parts.next().is_none().then_some(classes)
    }

    /// `action` through these classes and back.
    fn quantise(
        self,
        action: &Action,
        size: ImageSize,
        mask: &RopeMask,
        decoding: PickDecoding,
    ) -> Result<Action, ActionError> {
        let cell =
            |v: f64, extent: u32| ((v * f64::from(self.cells) / f64::from(extent)).floor() as u32).min(self.cells - 1);
        let (col, row) = (cell(action.pick().x, size.width), cell(action.pick().y, size.height));
        let (cw, ch) = (
            f64::from(size.width) / f64::from(self.cells),
            f64::from(size.height) / f64::from(self.cells),
        );
        let centre = PixelPoint::new((f64::from(col) + 0.5) * cw, (f64::from(row) + 0.5) * ch);
        let pick = match decoding {
            PickDecoding::CellCentre => centre,
            PickDecoding::OnRope => mask
                .pixels()
                .map(|(x, y)| PixelPoint::new(f64::from(x) + 0.5, f64::from(y) + 0.5))
                .filter(|p| cell(p.x, size.width) == col && cell(p.y, size.height) == row)
                .map(|p| ((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2), p))
                .fold(None, |best: Option<(f64, PixelPoint)>, (d2, p)| match best {
                    Some((b, _)) if b <= d2 => best,
                    _ => Some((d2, p)),
                })
                .map_or(centre, |(_, p)| p),
        };
        let bin = |v: f64, lo: f64, hi: f64, bins: u32| {
            let width = (hi - lo) / f64::from(bins);
            let k = (((v - lo) / width).floor() as u32).min(bins - 1);
            lo + (f64::from(k) + 0.5) * width
        };
        let theta = bin(action.theta(), 0.0, TAU, self.theta_bins);
        let length = bin(action.length_m(), MIN_LENGTH_M, MAX_LENGTH_M, self.length_bins);
        Action::new(size, pick, theta, length)
    }
}

/// The demonstration's own actions through the model's classes and decoding (all of them, or
/// one component), or through other [`Classes`] to measure what they would buy.
pub struct DiscretisedReplay {
    pub decoding: PickDecoding,
    pub parts: Discretised,
    /// `None`: the model's classes, through the model's own `ActionGrid` (over `region`) and
    /// decoding.
    pub classes: Option<Classes>,
    /// The part of the image the model's pick grid covers (unused with other `classes`, whose
    /// grid covers the whole image).
    pub region: PickRegion,
    /// The report name: the part's, with `@C/T/L` for other classes.
    pub name: String,
}

impl DiscretisedReplay {
    /// Through the model's classes, its pick grid over `region`.
    pub fn model(decoding: PickDecoding, parts: Discretised, region: PickRegion) -> Self {
        Self {
            decoding,
            parts,
            classes: None,
            region,
            name: parts.name().to_owned(),
        }
    }

    /// The ceiling a name asks for: a part's name (`discretised_replay`, `discretised_pick`, …),
    /// optionally followed by `@C/T/L` for other classes (e.g. `discretised_replay@40/72/10`).
    pub fn parse(name: &str, decoding: PickDecoding) -> Option<Self> {
        let (part, classes) = match name.split_once('@') {
            Some((part, classes)) => (part, Some(Classes::parse(classes)?)),
            None => (name, None),
        };
        let parts = Discretised::ALL.into_iter().find(|d| d.name() == part)?;
        Some(Self {
            decoding,
            parts,
            classes,
            region: PickRegion::WHOLE_IMAGE,
            name: name.to_owned(),
        })
    }
}

impl Ceiling for DiscretisedReplay {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError> {
        let Some(action) = demo.actions.get(view.step) else {
            return Ok(None);
        };
        let fail =
            |what: &str, e: ActionError| PolicyError::NoAction(format!("{what} the demonstration's action: {e}"));
        let decoded = match self.classes {
            Some(classes) => classes
                .quantise(action, view.current.size, view.mask, self.decoding)
                .map_err(|e| fail("quantising", e))?,
            None => {
                let grid = ActionGrid::new(view.current.size).with_region(self.region);
                let classes = grid.encode(action).map_err(|e| fail("encoding", e))?;
                decode(&grid, &classes, view.mask, self.decoding)
            }
        };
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

/// Turns an action into the nearest one an action space can express: through `classes`, or
/// through the model's own grid over `region` when `classes` is `None`, decoded as `decoding` says
/// against the current image's rope mask. `None` if the action cannot be encoded.
fn express(
    action: &Action,
    classes: Option<Classes>,
    region: PickRegion,
    size: ImageSize,
    mask: &RopeMask,
    decoding: PickDecoding,
) -> Option<Action> {
    match classes {
        Some(classes) => classes.quantise(action, size, mask, decoding).ok(),
        None => {
            let grid = ActionGrid::new(size).with_region(region);
            let encoded = grid.encode(action).ok()?;
            Some(decode(&grid, &encoded, mask, decoding))
        }
    }
}

/// The oracle's planner restricted to an action space (see the [module documentation](self)).
pub struct DiscretisedOracle {
    pub oracle: Oracle,
    pub decoding: PickDecoding,
    /// `None`: the model's classes, through its own `ActionGrid` over `region`.
    pub classes: Option<Classes>,
    pub region: PickRegion,
    /// `discretised_oracle`, with `@C/T/L` for other classes.
    pub name: String,
}

impl DiscretisedOracle {
    pub const NAME: &str = "discretised_oracle";

    /// Through the model's classes, its pick grid over `region`.
    pub fn model(oracle: Oracle, decoding: PickDecoding, region: PickRegion) -> Self {
        Self {
            oracle,
            decoding,
            classes: None,
            region,
            name: Self::NAME.to_owned(),
        }
    }

    /// The classes a name asks for: `Some(None)` for `discretised_oracle`, `Some(Some(classes))`
    /// for `discretised_oracle@C/T/L`, `None` for any other name.
    pub fn classes_of(name: &str) -> Option<Option<Classes>> {
        match name.split_once('@') {
            Some((Self::NAME, classes)) => Classes::parse(classes).map(Some),
            None if name == Self::NAME => Some(None),
            _ => None,
        }
    }

    /// The ceiling a name asks for (see [`Self::classes_of`]), its grid over the whole image.
    pub fn parse(name: &str, oracle: &Oracle, decoding: PickDecoding) -> Option<Self> {
        let classes = Self::classes_of(name)?;
        Some(Self {
            oracle: oracle.clone(),
            decoding,
            classes,
            region: PickRegion::WHOLE_IMAGE,
            name: name.to_owned(),
        })
    }
}

impl Ceiling for DiscretisedOracle {
    fn name(&self) -> &str {
        &self.name
    }

    fn act(&self, demo: &Demonstration, view: &StepView<'_>) -> Result<Option<Action>, PolicyError> {
        let state = view.state.ok_or_else(|| {
            PolicyError::NoAction("the oracle plans on the true state, which only the simulator reports".into())
        })?;
        let fail = |what: &str, e: String| PolicyError::NoAction(format!("{} {what}: {e}", self.name));
        let mut world =
            RopeWorld::new(self.oracle.demo.sim.clone(), demo.seed).map_err(|e| fail("world", e.to_string()))?;
        world
            .set_rope_state(state)
            .map_err(|e| fail("setting the true state", e.to_string()))?;
        let within = |a: &Action| {
            express(
                a,
                self.classes,
                self.region,
                view.current.size,
                view.mask,
                self.decoding,
            )
        };
        match demo.shape {
            Shape::OverhandKnot => plan_next_action_within(&world, &self.oracle.knot, &within)
                .map_err(|e| fail("knot planner", e.to_string())),
            Shape::L | Shape::S | Shape::W => plan_shape_step_within(&world, &demo.target, &self.oracle.demo, &within)
                .map_err(|e| fail("shape planner", e.to_string())),
            Shape::HandArrangedKnot => Err(PolicyError::NoAction(
                "the hand-arranged knot has no planner: no sequence of actions is known to reach it".into(),
            )),
        }
    }

    fn steps(&self, demo: &Demonstration) -> usize {
        self.oracle.steps(demo)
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

    fn red_rope_mask(rgb: &[u8]) -> RopeMask {
        segment(
            rgb,
            SIZE,
            &SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
        )
        .unwrap()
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
        let mask = red_rope_mask(&rgb);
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
        let replay = |parts| DiscretisedReplay::model(PickDecoding::OnRope, parts, PickRegion::WHOLE_IMAGE);
        let decoded = replay(Discretised::All).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(decoded.pick(), PixelPoint::new(65.5, 101.5));
        assert!((decoded.theta() - action.theta()).abs() < std::f64::consts::TAU / 36.0);
        assert!((decoded.length_m() - action.length_m()).abs() < 0.014 / 2.0 + 1e-9);
        assert!(decoded.theta() != action.theta() && decoded.length_m() != action.length_m());
        // Each part apart takes that component from the classes and keeps the others.
        let pick = replay(Discretised::Pick).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(
            (pick.pick(), pick.theta(), pick.length_m()),
            (decoded.pick(), action.theta(), action.length_m())
        );
        let angle = replay(Discretised::Angle).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(
            (angle.pick(), angle.theta(), angle.length_m()),
            (action.pick(), decoded.theta(), action.length_m())
        );
        let length = replay(Discretised::Length).act(&demo, &view(0)).unwrap().unwrap();
        assert_eq!(
            (length.pick(), length.theta(), length.length_m()),
            (action.pick(), action.theta(), decoded.length_m())
        );
        assert_eq!(replay(Discretised::Length).act(&demo, &view(1)).unwrap(), None);
        let names: Vec<&str> = Discretised::ALL.iter().map(|d| d.name()).collect();
        assert!(names.iter().all(|n| CEILINGS.contains(n)), "{names:?}");
        let centre = DiscretisedReplay::model(PickDecoding::CellCentre, Discretised::All, PickRegion::WHOLE_IMAGE);
        assert_eq!(
            centre.act(&demo, &view(0)).unwrap().unwrap().pick(),
            PixelPoint::new(66.0, 102.0)
        );
        // Through a model's grid over a region: the cells are the region's (here 6 x 6 px from
        // (0, 60)), so the cell centre moves.
        let region = PickRegion::new(0.0, 0.25, 0.5, 0.75).unwrap();
        let on_region = DiscretisedReplay::model(PickDecoding::CellCentre, Discretised::All, region);
        assert_eq!(
            on_region.act(&demo, &view(0)).unwrap().unwrap().pick(),
            PixelPoint::new(69.0, 99.0)
        );
        // The oracle refuses to act without the true state.
        let oracle = Oracle {
            demo: DemoConfig::default(),
            knot: KnotPlanConfig::default(),
        };
        assert!(oracle.act(&demo, &view(0)).is_err());
        assert_eq!(oracle.steps(&demo), 1);
    }

    #[test]
    fn other_classes_at_the_models_sizes_quantise_as_the_model_does_and_finer_ones_come_closer() {
        let rgb = image();
        let mask = red_rope_mask(&rgb);
        let grid = ActionGrid::new(SIZE);
        let mut coarse = 0.0;
        let mut fine = 0.0;
        for i in 0..200u32 {
            let f = f64::from(i);
            let pick = PixelPoint::new(20.0 + (f * 7.3) % 200.0, 90.0 + (f * 3.1) % 25.0);
            let action = Action::new(SIZE, pick, (f * 0.37) % TAU, 0.01 + (f * 0.0071) % 0.14).unwrap();
            for decoding in [PickDecoding::OnRope, PickDecoding::CellCentre] {
                let model = decode(&grid, &grid.encode(&action).unwrap(), &mask, decoding);
                assert_eq!(
                    Classes::MODEL.quantise(&action, SIZE, &mask, decoding).unwrap(),
                    model,
                    "{action:?}"
                );
            }
            let at = |c| {
                Classes::parse(c)
                    .unwrap()
                    .quantise(&action, SIZE, &mask, PickDecoding::CellCentre)
                    .unwrap()
            };
            let err = |a: Action| (a.pick().x - pick.x).abs() + (a.theta() - action.theta()).abs();
            coarse += err(at("20/36/10"));
            fine += err(at("80/144/40"));
        }
        assert!(
            fine < coarse / 3.0,
            "finer classes must come closer: {fine} against {coarse}"
        );
        for bad in ["", "40/72", "40/72/10/1", "0/72/10", "40/x/10", "5000/72/10"] {
            assert_eq!(Classes::parse(bad), None, "{bad:?}");
        }
        let named = DiscretisedReplay::parse("discretised_pick@40/72/10", PickDecoding::OnRope).unwrap();
        assert_eq!(
            (named.name(), named.parts),
            ("discretised_pick@40/72/10", Discretised::Pick)
        );
        assert_eq!(named.classes, Classes::parse("40/72/10"));
        assert!(DiscretisedReplay::parse("replay@40/72/10", PickDecoding::OnRope).is_none());
        assert!(DiscretisedReplay::parse("discretised_replay@40", PickDecoding::OnRope).is_none());
    }

    #[test]
    fn the_discretised_oracle_tries_each_candidate_as_the_space_expresses_it_once() {
        let rgb = image();
        let mask = red_rope_mask(&rgb);
        let grid = ActionGrid::new(SIZE);
        // Two candidates a pixel apart fall in the same classes: one action is tried for both.
        let near = [
            Action::new(SIZE, PixelPoint::new(100.0, 101.0), 0.30, 0.05).unwrap(),
            Action::new(SIZE, PixelPoint::new(101.0, 101.0), 0.31, 0.05).unwrap(),
            Action::new(SIZE, PixelPoint::new(180.0, 101.0), 2.00, 0.12).unwrap(),
        ];
        let within = |a: &Action| express(a, None, PickRegion::WHOLE_IMAGE, SIZE, &mask, PickDecoding::OnRope);
        let tried = crate::demonstrator::demonstration::expressed(&near, &within);
        assert_eq!(tried.len(), 2, "{tried:?}");
        for a in &near {
            let t = within(a).unwrap();
            assert!(tried.contains(&t));
            // What is tried is what a model of those classes would output.
            assert_eq!(grid.encode(a).unwrap(), grid.encode(&t).unwrap());
            let at = (t.pick().x as u32, t.pick().y as u32);
            assert!(mask.pixels().any(|p| p == at), "decoded on the rope: {t:?}");
        }
        assert_eq!(DiscretisedOracle::classes_of("discretised_oracle"), Some(None));
        assert_eq!(
            DiscretisedOracle::classes_of("discretised_oracle@80/144/10"),
            Some(Classes::parse("80/144/10"))
        );
        assert_eq!(DiscretisedOracle::classes_of("oracle@80/144/10"), None);
        assert_eq!(DiscretisedOracle::classes_of("discretised_oracle@80"), None);
        assert!(CEILINGS.contains(&DiscretisedOracle::NAME));
    }
}
