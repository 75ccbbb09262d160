//! The report's statistics and goals on made-up scores.

use ropeline_eval::results::wilson95;

use super::comparison::{mean_difference, rate_difference, verdict};
use super::goals;
use super::records::{Difference, FinalDistance, KnotScore, MethodScores, StageRecord};

fn knot(successes: usize, trials: usize) -> KnotScore {
    let (lo, hi) = wilson95(successes, trials);
    KnotScore {
        successes,
        trials,
        interval95: [lo, hi],
        pull_checked: successes,
        pull_held: successes,
    }
}

#[test]
fn differences_beyond_the_noise_are_named_and_the_rest_are_not() {
    // Active 5 ± 1 px against random 10 ± 1 px over 10 runs each: far outside the noise.
    let d = mean_difference((10.0, 1.0, 10), (5.0, 1.0, 10)).unwrap();
    assert!((d.difference + 5.0).abs() < 1e-12);
    assert!(d.beyond_noise && d.interval95[1] < 0.0, "{d:?}");
    // One run a side gives no interval.
    assert!(mean_difference((10.0, 0.0, 1), (5.0, 0.0, 1)).is_none());
    // The paper's 19/50 with active data against 6/50 without is beyond the noise; 11/50
    // against 6/50 is not.
    assert!(rate_difference(&knot(6, 50), &knot(19, 50)).beyond_noise);
    let close = rate_difference(&knot(6, 50), &knot(11, 50));
    assert!(!close.beyond_noise && close.interval95[0] < 0.0 && close.interval95[1] > 0.0);

    let named = Difference {
        measure: "L final distance (px)".into(),
        ..d
    };
    let sentence = verdict(&[named, close], "random_60000", "random_30000_active_30000");
    assert!(
        sentence.contains("1 of 2") && sentence.contains("random_30000_active_30000 better by 5.00"),
        "{sentence}"
    );
    let none = verdict(&[rate_difference(&knot(6, 50), &knot(11, 50))], "r", "a");
    assert!(none.contains("no difference"), "{none}");
}

fn method(name: &str, l_px: f64, l_mm: f64, knot_of_50: Option<usize>) -> MethodScores {
    MethodScores {
        method: name.into(),
        ceiling: name.contains("replay"),
        shapes: vec![FinalDistance {
            shape: "L".into(),
            runs: 10,
            mean_px: l_px,
            std_px: 1.0,
            mean_mm: l_mm,
            std_mm: 1.0,
        }],
        knot: knot_of_50.map(|k| knot(k, 50)),
    }
}

#[test]
fn goals_are_decided_from_the_scores_and_a_ceiling_below_the_knot_goal_says_so() {
    let stage = |wall_s| StageRecord {
        stage: "s".into(),
        wall_s,
        since_first_start_s: Some(2.0 * wall_s),
        bytes: 0,
    };
    let mut methods = vec![
        method("inverse_model", 8.0, 30.0, Some(21)),
        method("no_imitation", 9.0, 31.0, Some(11)),
        method("nearest_neighbour", 12.0, 40.0, None),
        method("tps_rpm", 10.0, 29.0, Some(1)),
        method("discretised_replay", 5.0, 10.0, Some(8)),
    ];
    let paper = [goals::PAPER];
    let goals = goals::goals(&methods, &[stage(3600.0), stage(7200.0)], &paper);
    assert_eq!(goals[0].met, Some(true), "{}", goals[0].sentence);
    assert!(goals[0].sentence.contains("3.0 h") && goals[0].sentence.contains("6.0 h"));
    // Closest in px, not in mm (TPS-RPM 29 against 30); the ceiling is not one of the four.
    assert_eq!(goals[1].met, Some(false));
    assert!(goals[1].sentence.contains("1 of 2") && goals[1].sentence.contains("L mm: tps_rpm 29.0 against 30.0"));
    // 21/50 with imitation, 11/50 without: met, and the ceiling's 8/50 is named.
    assert_eq!(goals[2].met, Some(true), "{}", goals[2].sentence);
    assert!(
        goals[2].sentence.contains("(discretised_replay) ties 8/50"),
        "{}",
        goals[2].sentence
    );
    assert!(!goals[2].sentence.contains("above what"), "{}", goals[2].sentence);

    methods[0] = method("inverse_model", 8.0, 28.0, Some(3));
    let goals = goals::goals(&methods, &[stage(20_000.0)], &paper);
    assert_eq!(goals[0].met, Some(false));
    assert_eq!(goals[1].met, Some(true), "{}", goals[1].sentence);
    assert_eq!(goals[2].met, Some(false));
    // 8/50's interval tops out under 20/50: the goal is out of these classes' reach.
    assert!(
        goals[2].sentence.contains("above what this action space allows"),
        "{}",
        goals[2].sentence
    );
    // Without the knot trials, nothing decides the knot goal.
    let none = goals::goals(&methods[2..4], &[], &paper);
    assert_eq!((none[1].met, none[2].met), (None, None));
}

#[test]
fn either_familys_model_meets_a_goal_and_each_is_judged_against_its_own_ceiling() {
    let methods = vec![
        method("inverse_model", 12.0, 40.0, Some(2)),
        method("no_imitation", 11.0, 39.0, Some(1)),
        method("spatial_model", 6.0, 20.0, Some(22)),
        method("spatial_no_imitation", 9.0, 30.0, Some(12)),
        method("nearest_neighbour", 10.0, 35.0, None),
        method("tps_rpm", 10.0, 29.0, None),
        method("discretised_oracle", 5.0, 10.0, Some(9)),
        method("discretised_oracle@96/72/10", 5.0, 10.0, Some(40)),
    ];
    let families = [
        goals::PAPER,
        goals::Learned {
            with_imitation: "spatial_model",
            without: "spatial_no_imitation",
            ceiling: "discretised_oracle@96/72/10",
        },
    ];
    let goals = goals::goals(&methods, &[], &families);
    assert_eq!(goals[1].met, Some(true), "{}", goals[1].sentence);
    assert!(
        goals[1].sentence.contains("inverse_model: missed on 2 of 2")
            && goals[1].sentence.contains("spatial_model: met on all 2"),
        "{}",
        goals[1].sentence
    );
    assert_eq!(goals[2].met, Some(true), "{}", goals[2].sentence);
    let s = &goals[2].sentence;
    assert!(
        s.contains("inverse_model: missed (2/50") && s.contains("(discretised_oracle) ties 9/50"),
        "{s}"
    );
    assert!(s.contains("above what this action space allows"), "{s}");
    assert!(
        s.contains("spatial_model: met (22/50") && s.contains("(discretised_oracle@96/72/10) ties 40/50"),
        "{s}"
    );
}
