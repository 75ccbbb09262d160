//! The collector's controllers: what to do next, given the current camera frame. (The
//! goal-conditioned `ropeline_schemas::policy::Policy` of the models is another thing: a
//! [`Controller`] may ask one, as active collection's goal-directed controller does.)

use std::f64::consts::TAU;
use std::time::Duration;

use crossbeam_channel::Receiver;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::action::{MAX_LENGTH_M, MIN_LENGTH_M};
use ropeline_schemas::bus::{ActionProposal, JsonMessage, RobotKeys};
use ropeline_schemas::{Action, ImageSize, PixelPoint, Source};
use ropeline_vision::RopeMask;
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

/// The current frame as a controller sees it.
pub struct FrameView<'a> {
    /// Frame id of the image.
    pub frame_id: u64,
    pub size: ImageSize,
    /// `rgb8` pixels.
    pub rgb: &'a [u8],
    /// The rope's pixels.
    pub mask: &'a RopeMask,
    /// Actions since the last reset (or the start): 0 means the frame follows a reset, not an action.
    pub since_reset: u64,
}

/// A controller's answer.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    Act {
        action: Action,
        source: Source,
    },
    /// Nothing to do yet (e.g. no proposal arrived); ask again.
    Wait,
    /// The controller is done.
    Stop,
}

/// Chooses the collector's actions. The collector asks it once per action, with the frame just
/// after the last one.
pub trait Controller {
    fn decide(&mut self, view: &FrameView<'_>) -> Decision;
}

/// The paper's self-supervised policy: a pick uniformly among the rope's pixels (anywhere in the
/// image if none is seen), θ ~ U[0, 2π), l ~ U[0.01, 0.15] m. Deterministic for a seed.
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn pick(&mut self, view: &FrameView<'_>) -> PixelPoint {
        let count = view.mask.count();
        let (x, y) = if count == 0 {
            (
                self.rng.random_range(0..view.size.width),
                self.rng.random_range(0..view.size.height),
            )
        } else {
            let k = self.rng.random_range(0..count);
            view.mask.pixels().nth(k).unwrap_or((0, 0))
        };
        // Uniform within the chosen pixel.
        let (dx, dy): (f64, f64) = (self.rng.random_range(0.0..1.0), self.rng.random_range(0.0..1.0));
        PixelPoint::new(f64::from(x) + dx, f64::from(y) + dy)
    }
}

impl Controller for RandomPolicy {
    fn decide(&mut self, view: &FrameView<'_>) -> Decision {
        let pick = self.pick(view);
        let theta = self.rng.random_range(0.0..TAU);
        let length = self.rng.random_range(MIN_LENGTH_M..=MAX_LENGTH_M);
        match Action::new(view.size, pick, theta, length) {
            Ok(action) => Decision::Act {
                action,
                source: Source::Random,
            },
            // Cannot happen for values drawn from the valid ranges; ask again rather than panic.
            Err(e) => {
                tracing::warn!("random policy drew an invalid action ({e}); drawing again");
                Decision::Wait
            }
        }
    }
}

/// Runs actions that arrive over Zenoh (e.g. from an external planner), in arrival order, each
/// recorded with the source it came with. Invalid proposals are logged and skipped.
pub struct ZenohPolicy {
    rx: Receiver<Vec<u8>>,
    _subscriber: Subscriber<()>,
    poll: Duration,
    skipped: u64,
}

impl ZenohPolicy {
    /// Subscribes to `key` (normally `RobotKeys::collector_actions`) on an open session.
    pub fn subscribe(session: &zenoh::Session, key: String) -> Result<Self, zenoh::Error> {
        let (tx, rx) = crossbeam_channel::unbounded();
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                let _ = tx.send(sample.payload().to_bytes().into_owned());
            })
            .wait()?;
        Ok(Self {
            rx,
            _subscriber: subscriber,
            poll: Duration::from_millis(200),
            skipped: 0,
        })
    }

    /// Subscribes to the proposals of the robot `keys` names, in its key space (a ROS 2 one carries
    /// each proposal's JSON in a `std_msgs/msg/String`).
    pub fn subscribe_keys(session: &zenoh::Session, keys: &RobotKeys) -> Result<Self, zenoh::Error> {
        let (tx, rx) = crossbeam_channel::unbounded();
        let space = keys.space();
        let subscriber = session
            .declare_subscriber(keys.collector_actions())
            .callback(move |sample| {
                let payload = sample.payload().to_bytes();
                // Undecodable proposals go on as they came and are refused, with a warning, by decide.
                let json = space.json_topic_json(&payload).unwrap_or_else(|_| payload.into_owned());
                let _ = tx.send(json);
            })
            .wait()?;
        Ok(Self {
            rx,
            _subscriber: subscriber,
            poll: Duration::from_millis(200),
            skipped: 0,
        })
    }

    /// Proposals refused so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

impl Controller for ZenohPolicy {
    fn decide(&mut self, view: &FrameView<'_>) -> Decision {
        let Ok(bytes) = self.rx.recv_timeout(self.poll) else {
            return Decision::Wait;
        };
        match decode_proposal(&bytes, view.size) {
            Ok((action, source)) => Decision::Act { action, source },
            Err(message) => {
                self.skipped += 1;
                tracing::warn!("skipping action proposal: {message}");
                Decision::Wait
            }
        }
    }
}

fn decode_proposal(bytes: &[u8], image: ImageSize) -> Result<(Action, Source), String> {
    let p = ActionProposal::from_json(bytes).map_err(|e| e.to_string())?;
    let action = Action::new(image, p.pick, p.theta_rad, p.length_m).map_err(|e| e.to_string())?;
    Ok((action, p.source))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

    fn observation_parts() -> (ImageSize, Vec<u8>, RopeMask) {
        let size = ImageSize::new(10, 10);
        let mut rgb = [40u8, 140, 50].repeat(100);
        for i in [11usize, 12, 13] {
            rgb[i * 3..i * 3 + 3].copy_from_slice(&[200, 20, 20]);
        }
        let mask = segment(
            &rgb,
            size,
            &SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
        )
        .unwrap();
        (size, rgb, mask)
    }

    #[test]
    fn random_picks_land_on_rope_pixels_and_are_seeded() {
        let (size, rgb, mask) = observation_parts();
        let view = FrameView {
            frame_id: 0,
            size,
            rgb: &rgb,
            mask: &mask,
            since_reset: 0,
        };
        let draw = |seed| {
            let mut p = RandomPolicy::new(seed);
            (0..50).map(|_| p.decide(&view)).collect::<Vec<_>>()
        };
        let a = draw(7);
        assert_eq!(a, draw(7));
        assert_ne!(a, draw(8));
        for d in a {
            let Decision::Act { action, source } = d else {
                panic!("random policy always acts")
            };
            assert_eq!(source, Source::Random);
            let (x, y) = (action.pick().x.floor() as u32, action.pick().y.floor() as u32);
            assert!(
                y == 1 && (1..=3).contains(&x),
                "pick {:?} not on the rope",
                action.pick()
            );
        }
    }

    #[test]
    fn proposals_are_validated() {
        let size = ImageSize::new(10, 10);
        let ok = br#"{"pick":{"x":1.0,"y":2.0},"theta_rad":1.0,"length_m":0.05,"source":"active"}"#;
        assert_eq!(decode_proposal(ok, size).unwrap().1, Source::Active);
        let far = br#"{"pick":{"x":11.0,"y":2.0},"theta_rad":1.0,"length_m":0.05,"source":"active"}"#;
        assert!(
            decode_proposal(far, size)
                .unwrap_err()
                .contains("not a finite point inside")
        );
        assert!(decode_proposal(b"nonsense", size).is_err());
    }
}
