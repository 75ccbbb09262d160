//! The goal-directed collector controller: sample a goal, ask the inverse model for the action toward
//! it, and keep score of how close the rope gets.
//!
//! Distance to a goal is [`thumbnail_distance`]: the mean absolute difference of the two images'
//! 32×32 area-averaged thumbnails, per byte (0 = identical, 255 = opposite). It is cheap (a few
//! microseconds) and needs no segmentation; it measures how the whole picture changes, which is
//! what the goal image asks for, but it is not the TPS-RPM rope distance of the evaluation.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_collect::{Controller, Decision, FrameView, RandomPolicy};
use ropeline_schemas::policy::{Observation, Policy};
use ropeline_schemas::{ImageSize, Source};
use ropeline_vision::thumbnail;
use serde::{Deserialize, Serialize};

use crate::goals::GoalBuffer;

/// The mean absolute difference of the 32×32 thumbnails of two `rgb8` images, 0–255; `None` if
/// either buffer does not match its size.
pub fn thumbnail_distance(a: &[u8], a_size: ImageSize, b: &[u8], b_size: ImageSize) -> Option<f64> {
    let (ta, tb) = (thumbnail(a, a_size).ok()?, thumbnail(b, b_size).ok()?);
    Some(thumb_distance(&ta, &tb))
}

fn thumb_distance(a: &[u8], b: &[u8]) -> f64 {
    let sum: u64 = a.iter().zip(b).map(|(x, y)| u64::from(x.abs_diff(*y))).sum();
    sum as f64 / a.len().max(1) as f64
}

/// How the rope fared toward one goal over a round.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct GoalProgress {
    pub goal: usize,
    pub label: String,
    /// Actions taken toward this goal (fallbacks included).
    pub actions: u64,
    /// Actions whose result was seen (not followed by a reset), which the means cover.
    pub measured: u64,
    /// Mean thumbnail distance to the goal before a measured action.
    pub mean_before: Option<f64>,
    /// Mean thumbnail distance to the goal after a measured action.
    pub mean_after: Option<f64>,
    /// The closest the rope came to the goal after any action.
    pub best_after: Option<f64>,
}

/// Everything the policy counted.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PolicyStats {
    /// Actions proposed to the collector.
    pub actions: u64,
    /// Of those, the ones the model predicted (source `active`).
    pub predicted: u64,
    /// Of those, random actions taken because the model failed (source `random`).
    pub fallbacks: u64,
    /// One entry per goal of the buffer, in buffer order.
    pub goals: Vec<GoalProgress>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    actions: u64,
    measured: u64,
    before: f64,
    after: f64,
    best: Option<f64>,
}

/// The goal pursued now and the distance before the last action.
#[derive(Debug, Clone, Copy)]
struct Pursuit {
    goal: usize,
    actions_left: u32,
    before: Option<f64>,
}

/// A collector [`Controller`] that drives the rope toward goals sampled from a [`GoalBuffer`],
/// with the actions of a [`Policy`] (the inverse model). Deterministic for a seed and model.
pub struct GoalDirectedPolicy<M> {
    model: M,
    goals: GoalBuffer,
    thumbs: Vec<Vec<u8>>,
    rng: ChaCha8Rng,
    fallback: RandomPolicy,
    actions_per_goal: u32,
    pursuit: Option<Pursuit>,
    tallies: Vec<Tally>,
    stats: PolicyStats,
}

impl<M: Policy> GoalDirectedPolicy<M> {
    /// Pursues each sampled goal for `actions_per_goal` actions (at least 1; the paper samples a
    /// goal per action) or until a reset, whichever comes first.
    pub fn new(model: M, goals: GoalBuffer, seed: u64, actions_per_goal: u32) -> Self {
        let size = goals.image_size();
        let thumbs = goals
            .images()
            .iter()
            .map(|im| thumbnail(im, size).unwrap_or_default())
            .collect();
        let tallies = vec![Tally::default(); goals.len()];
        Self {
            model,
            thumbs,
            rng: ChaCha8Rng::seed_from_u64(seed),
            fallback: RandomPolicy::new(seed ^ 0xFA11_BAC4),
            actions_per_goal: actions_per_goal.max(1),
            pursuit: None,
            tallies,
            stats: PolicyStats::default(),
            goals,
        }
    }

    /// Counts so far, with per-goal progress.
    pub fn stats(&self) -> PolicyStats {
        let mut stats = self.stats.clone();
        stats.goals = self
            .tallies
            .iter()
            .enumerate()
            .map(|(goal, t)| progress(goal, self.goals.labels().get(goal), t))
            .collect();
        stats
    }

    /// Scores the last action on the frame it produced, unless a reset came in between.
    fn score_last(&mut self, view: &FrameView<'_>) {
        let Some(p) = self.pursuit.as_mut() else { return };
        let (goal, before) = (p.goal, p.before.take());
        if view.since_reset == 0 {
            // The rope was reset: the frame says nothing about the action; pick a new goal.
            self.pursuit = None;
            return;
        }
        let (Some(before), Some(after)) = (before, self.distance(view, goal)) else {
            return;
        };
        let t = &mut self.tallies[goal];
        t.measured += 1;
        t.before += before;
        t.after += after;
        t.best = Some(t.best.map_or(after, |b| b.min(after)));
    }

    fn distance(&self, view: &FrameView<'_>, goal: usize) -> Option<f64> {
        let now = thumbnail(view.rgb, view.size).ok()?;
        let g = self.thumbs.get(goal).filter(|t| !t.is_empty())?;
        Some(thumb_distance(&now, g))
    }

    /// The goal to pursue now: the current one while it has actions left, else a fresh sample.
    fn goal(&mut self) -> usize {
        match self.pursuit.as_mut() {
            Some(p) if p.actions_left > 0 => {
                p.actions_left -= 1;
                p.goal
            }
            _ => {
                let goal = self.rng.random_range(0..self.goals.len());
                self.pursuit = Some(Pursuit {
                    goal,
                    actions_left: self.actions_per_goal - 1,
                    before: None,
                });
                goal
            }
        }
    }

    fn predict(&self, view: &FrameView<'_>, goal: usize) -> Result<ropeline_schemas::Action, String> {
        let current = Observation::new(view.size, view.rgb).map_err(|e| e.to_string())?;
        let image = &self.goals.images()[goal];
        let target = Observation::new(self.goals.image_size(), image).map_err(|e| e.to_string())?;
        self.model.act(&current, &target).map_err(|e| e.to_string())
    }
}

impl<M: Policy> Controller for GoalDirectedPolicy<M> {
    fn decide(&mut self, view: &FrameView<'_>) -> Decision {
        self.score_last(view);
        let goal = self.goal();
        let before = self.distance(view, goal);
        if let Some(p) = self.pursuit.as_mut() {
            p.before = before;
        }
        self.tallies[goal].actions += 1;
        self.stats.actions += 1;
        match self.predict(view, goal) {
            Ok(action) => {
                self.stats.predicted += 1;
                Decision::Act {
                    action,
                    source: Source::Active,
                }
            }
            Err(e) => {
                self.stats.fallbacks += 1;
                tracing::warn!(
                    "the {} could not predict an action toward goal {goal} ({e}); taking a random action instead \
                     (recorded with source random)",
                    self.model.name()
                );
                self.fallback.decide(view)
            }
        }
    }
}

fn progress(goal: usize, label: Option<&String>, t: &Tally) -> GoalProgress {
    let mean = |sum: f64| (t.measured > 0).then(|| sum / t.measured as f64);
    GoalProgress {
        goal,
        label: label.cloned().unwrap_or_default(),
        actions: t.actions,
        measured: t.measured,
        mean_before: mean(t.before),
        mean_after: mean(t.after),
        best_after: t.best,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_schemas::policy::PolicyError;
    use ropeline_schemas::{Action, PixelPoint};
    use ropeline_vision::{RopeColour, SegmentConfig, TableColour, segment};

    /// Acts at the image centre, or fails when told to.
    struct Fixed {
        fail: bool,
    }

    impl Policy for Fixed {
        fn name(&self) -> &str {
            "fixed"
        }
        fn act(&self, current: &Observation<'_>, _goal: &Observation<'_>) -> Result<Action, PolicyError> {
            if self.fail {
                return Err(PolicyError::NoAction("told to fail".into()));
            }
            let c = PixelPoint::new(
                f64::from(current.size.width) / 2.0,
                f64::from(current.size.height) / 2.0,
            );
            Action::new(current.size, c, 1.0, 0.05).map_err(|e| PolicyError::NoAction(e.to_string()))
        }
    }

    fn buffer() -> GoalBuffer {
        let mut c = ropeline_sim::SimConfig::default();
        c.camera.width_px = 48;
        c.camera.height_px = 48;
        GoalBuffer::generate(3, 5, &c).unwrap()
    }

    fn run(fail: bool) -> (Vec<Decision>, PolicyStats) {
        let goals = buffer();
        let size = goals.image_size();
        let rgb = goals.images()[0].clone();
        let mask = segment(
            &rgb,
            size,
            &SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
        )
        .unwrap();
        let mut p = GoalDirectedPolicy::new(Fixed { fail }, goals, 9, 2);
        let decisions = (0..6)
            .map(|k| {
                p.decide(&FrameView {
                    frame_id: k,
                    size,
                    rgb: &rgb,
                    mask: &mask,
                    since_reset: k,
                })
            })
            .collect();
        (decisions, p.stats())
    }

    #[test]
    fn acts_with_source_active_and_scores_goals() {
        let (decisions, stats) = run(false);
        assert!(decisions.iter().all(|d| matches!(
            d,
            Decision::Act {
                source: Source::Active,
                ..
            }
        )));
        assert_eq!((stats.actions, stats.predicted, stats.fallbacks), (6, 6, 0));
        assert_eq!(stats.goals.len(), 3);
        assert_eq!(stats.goals.iter().map(|g| g.actions).sum::<u64>(), 6);
        // Every action but the first is measured (the frame never changes, so before = after).
        assert_eq!(stats.goals.iter().map(|g| g.measured).sum::<u64>(), 5);
        assert_eq!(run(false), (decisions, stats), "deterministic for a seed");
    }

    #[test]
    fn failed_predictions_fall_back_to_random_actions() {
        let (decisions, stats) = run(true);
        assert_eq!((stats.predicted, stats.fallbacks), (0, 6));
        assert!(decisions.iter().all(|d| matches!(
            d,
            Decision::Act {
                source: Source::Random,
                ..
            }
        )));
    }
}
