//! The hand-tied overhand-knot demonstration and the perturbed start states of repeats, in the
//! real simulator.

use ropeline_eval::demonstrator::hand_knot::demonstrate_knot;
use ropeline_eval::demonstrator::{DemoConfig, Shape, perturb_state};
use ropeline_eval::knot::analyse;
use ropeline_sim::{RopeWorld, SimConfig};

#[test]
fn the_hand_arranged_knot_goes_from_straight_to_an_overhand_knot() {
    let cfg = DemoConfig::default();
    let demos: Vec<_> = [1, 2].map(|seed| demonstrate_knot(seed, &cfg).unwrap()).into();
    for demo in &demos {
        let reports: Vec<_> = demo.states.iter().map(analyse).collect();
        for (t, r) in reports.iter().enumerate() {
            eprintln!(
                "seed {} keyframe {t}: crossings {} reduced {} determinant {:?} overhand {}",
                demo.seed,
                r.crossings,
                r.reduced_crossings,
                r.determinant,
                r.is_overhand()
            );
        }
        assert!(!reports[0].is_knotted, "seed {}: the start is knotted", demo.seed);
        assert!(
            reports[reports.len() - 1].is_overhand(),
            "seed {}: {reports:?}",
            demo.seed
        );
        // Only the last keyframe is the knot: the loop and the end passed over are not yet knots.
        assert!(reports[..reports.len() - 1].iter().all(|r| !r.is_knotted));
        assert!((4..=6).contains(&demo.images.len()), "{} images", demo.images.len());
        assert_eq!(demo.states.len(), demo.images.len());
        assert!(demo.actions.is_empty(), "arranged by hand: no robot actions");
        assert_eq!(demo.id, format!("sim-hand_arranged_knot-{}", demo.seed));
        assert_eq!(demo.shape, Shape::HandArrangedKnot, "an extra, never the knot task");
        assert_eq!(demo.target.len(), cfg.sim.rope.segments);
        let size = demo.image_size.pixel_count() as usize * 3;
        assert!(demo.images.iter().all(|img| img.len() == size));
        assert!(
            demo.images.windows(2).all(|w| w[0] != w[1]),
            "every step changes the picture"
        );
    }
    assert_ne!(demos[0].images, demos[1].images);
    assert_eq!(
        demos[0],
        demonstrate_knot(1, &cfg).unwrap(),
        "a seed gives the same demonstration"
    );
}

#[test]
fn a_perturbed_start_is_seeded_bounded_and_accepted_by_the_simulator() {
    let config = SimConfig {
        rope: ropeline_sim::RopeConfig {
            initial_bend_std_rad: 0.0,
            ..SimConfig::default().rope
        },
        ..SimConfig::default()
    };
    let mut world = RopeWorld::new(config.clone(), 0).unwrap();
    let start = world.rope_state();
    let seg = config.rope.segment_length_m();
    assert_eq!(perturb_state(&start, 5, 0.0), start);
    assert_eq!(perturb_state(&start, 5, f64::NAN), start);
    let amplitude = 0.02;
    let a = perturb_state(&start, 5, amplitude);
    assert_eq!(a, perturb_state(&start, 5, amplitude), "deterministic for a seed");
    assert_ne!(a, perturb_state(&start, 6, amplitude));
    let moved: Vec<f64> = start
        .segments
        .iter()
        .zip(&a.segments)
        .map(|(p, q)| p.table_point().distance(q.table_point()))
        .collect();
    let worst = moved.iter().copied().fold(0.0, f64::max);
    eprintln!("largest displacement {worst:.4} m of {amplitude}");
    assert!(worst <= amplitude + 1e-12 && worst > 0.3 * amplitude, "{moved:?}");
    assert_eq!(moved[0], 0.0, "the clamped segment does not move");
    assert!(
        start.segments.iter().zip(&a.segments).all(|(p, q)| p.z == q.z),
        "heights kept"
    );
    for w in a.segments.windows(2) {
        let d = w[0].distance(&w[1]);
        assert!((d - seg).abs() < 0.02 * seg, "spacing {d}");
    }
    world.set_rope_state(&a).unwrap();
    for seed in 1..=5 {
        let b = perturb_state(&start, seed, amplitude);
        let worst = start
            .segments
            .iter()
            .zip(&b.segments)
            .map(|(p, q)| p.table_point().distance(q.table_point()))
            .fold(0.0, f64::max);
        assert!(worst <= amplitude + 1e-12, "seed {seed}: {worst}");
        RopeWorld::new(config.clone(), seed)
            .unwrap()
            .set_rope_state(&b)
            .unwrap();
    }
    let settled = world.rope_state();
    let drift = a
        .segments
        .iter()
        .zip(&settled.segments)
        .map(|(p, q)| p.table_point().distance(q.table_point()))
        .fold(0.0, f64::max);
    eprintln!("settled within {drift:.4} m of the perturbed state");
    assert!(!analyse(&settled).is_knotted);
}
