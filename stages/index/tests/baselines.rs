//! Both baselines through the shared `Policy` trait, on synthetic rope images.

use ropeline_index::{Entry, Filter, KnnIndex, NearestNeighbourPolicy, TpsRpmPolicy};
use ropeline_schemas::policy::{Observation, Policy};
use ropeline_schemas::{CameraCalibration, ImageSize, Source, Split};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour, thumbnail};

const SIZE: ImageSize = ImageSize::new(160, 120);

/// A red rope (a horizontal band, 4 px thick, from x0 to x0 + 80) on a green table; `bend` lifts
/// its right end.
fn image(x0: f64, y0: f64, bend: f64) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(SIZE.pixel_count() as usize * 3);
    for y in 0..SIZE.height {
        for x in 0..SIZE.width {
            let (xf, yf) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let s = (xf - x0) / 80.0;
            let centre = y0 - bend * s.clamp(0.0, 1.0).powi(2);
            let on = (0.0..=1.0).contains(&s) && (yf - centre).abs() < 2.0;
            rgb.extend_from_slice(if on { &[200, 20, 20] } else { &[40, 140, 40] });
        }
    }
    rgb
}

fn tps_policy() -> TpsRpmPolicy {
    let seg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
    // 160 px span 0.32 m: 2 mm per pixel.
    TpsRpmPolicy::new(seg, CameraCalibration::top_down(SIZE, 0.32).unwrap())
}

#[test]
fn tps_baseline_picks_a_moved_point_and_drags_toward_the_goal() {
    let policy = tps_policy();
    let (cur, goal) = (image(30.0, 60.0, 0.0), image(30.0, 60.0, 25.0));
    let (c, g) = (
        Observation::new(SIZE, &cur).unwrap(),
        Observation::new(SIZE, &goal).unwrap(),
    );
    let plan = policy.plan(&c, &g).unwrap();
    // Only the right part moves (up in the image = +y on the table): the pick is on the right half of
    // the rope and the drag points up.
    assert!(plan.pick.x > 60.0 && (plan.pick.y - 60.0).abs() < 3.0, "{plan:?}");
    assert!(plan.drop.y < plan.pick.y, "{plan:?}");
    assert!(plan.theta > 0.3 && plan.theta < std::f64::consts::PI - 0.3, "{plan:?}");
    assert!(plan.in_range, "{plan:?}");
    let action = policy.act(&c, &g).unwrap();
    assert_eq!(action.pick(), plan.pick);
    assert_eq!(policy.name(), "tps_rpm");

    // A tiny change is reported as outside [1, 15] cm and clamped.
    let near = image(30.0, 60.0, 2.0);
    let plan = policy.plan(&c, &Observation::new(SIZE, &near).unwrap()).unwrap();
    assert!(!plan.in_range && plan.length_m < 0.01, "{plan:?}");
    let a = policy.act(&c, &Observation::new(SIZE, &near).unwrap()).unwrap();
    assert_eq!(a.length_m(), 0.01);
}

#[test]
fn tps_baseline_reports_an_empty_image() {
    let policy = tps_policy();
    let cur = image(30.0, 60.0, 0.0);
    let empty = image(500.0, 60.0, 0.0);
    let err = policy.act(
        &Observation::new(SIZE, &cur).unwrap(),
        &Observation::new(SIZE, &empty).unwrap(),
    );
    assert!(err.is_err());
}

#[test]
fn nearest_neighbour_baseline_returns_the_recorded_action() {
    let images: Vec<Vec<u8>> = (0..6)
        .map(|i| image(10.0 + 10.0 * f64::from(i), 40.0, 5.0 * f64::from(i)))
        .collect();
    let mut data = Vec::new();
    let mut entries = Vec::new();
    for i in 0..5 {
        data.extend(thumbnail(&images[i], SIZE).unwrap());
        data.extend(thumbnail(&images[i + 1], SIZE).unwrap());
        entries.push(Entry {
            transition_id: format!("t{i}"),
            episode_id: "e".into(),
            split: Split::Train,
            round: 0,
            source: Source::Random,
            image_width: SIZE.width,
            image_height: SIZE.height,
            pick_px_x: 10.0 * i as f32 + 5.0,
            pick_px_y: 40.0,
            theta_rad: 0.1 * i as f64,
            length_m: 0.02,
        });
    }
    let policy = NearestNeighbourPolicy {
        index: KnnIndex::from_parts(1, entries, data).unwrap(),
        filter: Filter::default(),
    };
    let obs = |i: usize| Observation::new(SIZE, &images[i]).unwrap();
    let a = policy.act(&obs(3), &obs(4)).unwrap();
    assert_eq!((a.pick().x, a.theta()), (35.0, 0.30000000000000004));
    let boxed: Vec<Box<dyn Policy>> = vec![Box::new(policy), Box::new(tps_policy())];
    assert!(boxed.iter().all(|p| p.act(&obs(1), &obs(2)).is_ok()));
}
