use std::path::Path;

use base64::Engine;
use plotters::prelude::*;
use ropeline_schemas::seeded::SplitMix64;
use ropeline_schemas::{ImageSize, PixelPoint};

use super::canvas::{self, font, render_png};
use super::figures;
use super::*;
use crate::results::*;

const SIZE: ImageSize = ImageSize::new(48, 48);

fn image(shade: u8) -> Vec<u8> {
    (0..SIZE.width * SIZE.height)
        .flat_map(|i| [shade, (i % 256) as u8, 255 - shade])
        .collect()
}

fn action(x: f64, y: f64) -> DrawnAction {
    DrawnAction {
        pick: PixelPoint::new(x, y),
        drop: PixelPoint::new(x + 10.0, y + 5.0),
    }
}

fn curve(method: &str, base: f64) -> MethodCurve {
    let steps = (1..=4)
        .map(|step| StepStat {
            step,
            mean_px: base / step as f64,
            std_px: 1.5 + step as f64 * 0.25,
            n: 10,
        })
        .collect();
    let runs = vec![RunRecord {
        demo: "L-0".into(),
        repeat: 0,
        distances_px: vec![base, base / 2.0],
        distances_mm: vec![base * 2.0, base],
        snapped_steps: 1,
        knotted: None,
    }];
    MethodCurve {
        method: method.into(),
        steps,
        runs,
        failed: Vec::new(),
        steps_mm: Vec::new(),
        ceiling: method == "replay",
    }
}

fn shape(name: &str) -> ShapeResult {
    ShapeResult {
        shape: name.into(),
        demos: vec![format!("{name}-0")],
        curves: vec![curve("inverse_model", 20.0), curve("no_imitation", 35.0)],
        held_out: false,
    }
}

fn results() -> EvalResults {
    EvalResults {
        settings: EvalSettings {
            model: "model-a (card 1234)".into(),
            snapshot: Some(7),
            rope: "red_nylon".into(),
            table: "grey".into(),
            repeats: 10,
            demos_per_shape: 2,
            points: 200,
            code_version: "test".into(),
            wall_s: 12.5,
        },
        methods: vec!["inverse_model".into(), "no_imitation".into()],
        shapes: vec![shape("L"), shape("S")],
        knot: vec![
            KnotResult {
                method: "inverse_model".into(),
                trials: 50,
                successes: 19,
                held_out_trials: 0,
                held_out_successes: 0,
                ceiling: false,
                interval95: None,
                pull_checked: 0,
                pull_held: 0,
            },
            KnotResult {
                method: "no_imitation".into(),
                trials: 50,
                successes: 11,
                held_out_trials: 0,
                held_out_successes: 0,
                ceiling: false,
                interval95: None,
                pull_checked: 0,
                pull_held: 0,
            },
        ],
        generalisation: vec![GeneralisationResult {
            condition: "white_jute rope on green table".into(),
            rope: "white_jute".into(),
            table: "green".into(),
            shapes: vec![shape("L")],
        }],
        coupling: Some(PickCoupling {
            steps: 40,
            within_one_cell: 9,
        }),
    }
}

fn strip(shape: &str) -> ExecutionStrip {
    ExecutionStrip {
        shape: shape.into(),
        method: "inverse_model".into(),
        image_size: SIZE,
        demo_images: vec![image(10), image(80), image(150)],
        robot_images: vec![image(20), image(90), image(160)],
        actions: vec![action(5.0, 5.0), action(20.0, 30.0)],
    }
}

fn heatmap() -> PickHeatmap {
    let grid = ropeline_schemas::action::PICK_GRID as usize;
    let mut probs = vec![0.5 / (grid * grid) as f32; grid * grid];
    probs[grid * 5 + 7] = 0.5;
    PickHeatmap {
        title: "step 1".into(),
        image_size: SIZE,
        image: image(40),
        goal: image(200),
        pick_probs: probs,
        chosen: action(18.0, 13.0),
    }
}

/// `per_cluster` samples around each of two far-apart centres in 8-D, labelled by cluster.
fn clusters(per_cluster: usize, seed: u64) -> (Vec<Vec<f32>>, Vec<usize>) {
    let mut rng = SplitMix64::new(seed);
    let mut points = Vec::new();
    let mut labels = Vec::new();
    for cluster in 0..2 {
        for _ in 0..per_cluster {
            points.push(
                (0..8)
                    .map(|_| (cluster as f64 * 10.0 + rng.gaussian()) as f32)
                    .collect(),
            );
            labels.push(cluster);
        }
    }
    (points, labels)
}

fn features() -> Vec<FeatureSample> {
    let (points, labels) = clusters(5, 3);
    points
        .into_iter()
        .zip(labels)
        .enumerate()
        .map(|(i, (features, label))| FeatureSample {
            label: format!("ep{label}-step{i}"),
            features,
            thumbnail: vec![if label == 0 { 30 } else { 220 }; 32 * 32 * 3],
        })
        .collect()
}

fn decode(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert!(!bytes.is_empty(), "{} is empty", path.display());
    let (size, rgb) = ropeline_vision::decode_png(&bytes).unwrap();
    assert_eq!(rgb.len(), (size.width * size.height * 3) as usize);
    (size.width, size.height)
}

fn full_report(dir: &Path) -> ReportFiles {
    let results = results();
    let strips = [strip("L"), strip("S")];
    let heatmaps = [heatmap()];
    let features = features();
    let input = ReportInput {
        results: &results,
        strips: &strips,
        heatmaps: &heatmaps,
        features: &features,
        tsne_seed: 1,
    };
    write_report(&input, dir).unwrap()
}

#[test]
fn writes_every_figure_as_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("new/report");
    let files = full_report(&out);
    let names: Vec<String> = files
        .figures
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    let expected = [
        "fig1_pick_heatmap_0.png",
        "fig2_tsne.png",
        "fig4_distance_vs_step.png",
        "fig4_generalisation.png",
        "fig5_L.png",
        "fig5_S.png",
        "fig6_knot_table.png",
    ];
    assert_eq!(names, expected);
    for path in &files.figures {
        let (w, h) = decode(path);
        assert!(
            (200..6000).contains(&w) && (100..4000).contains(&h),
            "{}: {w}×{h}",
            path.display()
        );
    }
    // Two shapes side by side: the panels are laid out across, not down.
    let (w, h) = decode(&out.join("fig4_distance_vs_step.png"));
    assert!(w > h, "fig4 is {w}×{h}");
    assert!(files.html.is_file() && files.json.is_file());
}

#[test]
fn json_holds_the_input_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let files = full_report(dir.path());
    let parsed: ReportJson = serde_json::from_str(&std::fs::read_to_string(&files.json).unwrap()).unwrap();
    assert_eq!(parsed.results, results());
    let steps = &parsed.results.shapes[1].curves[1].steps;
    assert_eq!(steps[2].mean_px, 35.0 / 3.0);
    assert_eq!(steps[2].std_px, 2.25);
    assert_eq!(parsed.results.knot[0].successes, 19);
    assert_eq!(parsed.results.knot[1].trials, 50);
    assert_eq!(parsed.tsne.len(), features().len());
    assert_eq!(parsed.tsne[0].label, features()[0].label);
    assert!(parsed.tsne.iter().all(|p| p.x.is_finite() && p.y.is_finite()));
    assert_eq!(parsed.heatmaps[0].pick_probs, heatmap().pick_probs);
    assert_eq!(parsed.strips[1].actions, strip("S").actions);
    assert_eq!(parsed.strips[1].file, "fig5_S.png");
}

#[test]
fn html_embeds_every_figure_and_links_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let files = full_report(dir.path());
    let html = std::fs::read_to_string(&files.html).unwrap();
    for path in &files.figures {
        let data = base64::engine::general_purpose::STANDARD.encode(std::fs::read(path).unwrap());
        assert!(
            html.contains(&format!("data:image/png;base64,{data}\"")),
            "{} not embedded",
            path.display()
        );
    }
    assert_eq!(html.matches("data:image/png;base64,").count(), files.figures.len());
    assert!(!html.to_lowercase().contains("http"), "the page must not link anywhere");
    assert!(!html.contains("<script") && !html.contains("<link"));
    assert!(html.contains("model-a (card 1234)") && html.contains("19 / 50") && html.contains("38.0 %"));
    // Each run's own last step: the one run of `curve("inverse_model", 20.0)` ends at 10 px, 20 mm.
    assert!(
        html.contains("10.0 &plusmn; 0.0 px<br>20.0 &plusmn; 0.0 mm"),
        "final-distance table"
    );
    assert!(html.contains("n = 1, snapped 50 %"), "snap rate beside the distance");
    assert!(html.contains("38.0 % (25.9–51.8)"), "knot rate with its 95 % interval");
    assert!(html.contains("within one grid cell of the demonstrator on 9 of 40 steps"));
    assert!(html.contains("white_jute rope on green table"));
}

#[test]
fn missing_inputs_skip_their_figures() {
    let dir = tempfile::tempdir().unwrap();
    let mut results = results();
    results.knot.clear();
    results.generalisation.clear();
    let few = &features()[..4];
    let input = ReportInput {
        results: &results,
        strips: &[],
        heatmaps: &[],
        features: few,
        tsne_seed: 1,
    };
    let files = write_report(&input, dir.path()).unwrap();
    let names: Vec<_> = files
        .figures
        .iter()
        .map(|p| p.file_name().unwrap().to_owned())
        .collect();
    assert_eq!(names, ["fig4_distance_vs_step.png"]);
    assert!(!dir.path().join("fig6_knot_table.png").exists() && !dir.path().join("fig2_tsne.png").exists());
    let html = std::fs::read_to_string(&files.html).unwrap();
    assert!(html.contains("Fig. 2 (t-SNE of image features) skipped: 4 feature samples given"));
    assert!(html.contains("Fig. 6 (knot-tying success) skipped"));
    let parsed: ReportJson = serde_json::from_str(&std::fs::read_to_string(&files.json).unwrap()).unwrap();
    assert!(parsed.tsne.is_empty());
}

#[test]
fn odd_input_is_drawn_around_not_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let mut results = results();
    results.shapes[0].curves[0].steps[1].mean_px = f64::NAN;
    results.shapes[0].curves[1].steps[2].std_px = f64::INFINITY;
    results.shapes[1].curves[0].steps.clear();
    results.shapes.push(ShapeResult {
        shape: "W/odd name".into(),
        demos: vec![],
        curves: vec![],
        held_out: true,
    });
    results.knot.push(KnotResult {
        method: "tps_rpm".into(),
        trials: 0,
        successes: 0,
        held_out_trials: 0,
        held_out_successes: 0,
        ceiling: false,
        interval95: None,
        pull_checked: 0,
        pull_held: 0,
    });
    let mut bad = strip("L");
    bad.robot_images[1].truncate(10); // a frame of the wrong size
    bad.actions.push(DrawnAction {
        pick: PixelPoint::new(f64::NAN, 0.0),
        drop: PixelPoint::new(1.0, 1.0),
    });
    let mut empty = strip("L");
    empty.demo_images.clear();
    empty.robot_images.clear();
    let mut hm = heatmap();
    hm.pick_probs.truncate(7);
    hm.image_size = ImageSize::new(0, 0);
    let mut feats = features();
    feats[0].thumbnail.clear();
    feats[1].features = vec![f32::NAN; 3];
    let strips = [bad, empty];
    let heatmaps = [hm];
    let input = ReportInput {
        results: &results,
        strips: &strips,
        heatmaps: &heatmaps,
        features: &feats,
        tsne_seed: 9,
    };
    let files = write_report(&input, dir.path()).unwrap();
    for path in &files.figures {
        decode(path);
    }
    let names: Vec<_> = files
        .figures
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert!(names.contains(&"fig5_L_inverse_model.png".into()) && names.contains(&"fig5_L_inverse_model_2.png".into()));
}

#[test]
fn text_is_rendered_with_the_embedded_font() {
    assert!(canvas::register_font(), "DejaVu Sans must load");
    let path = Path::new("text.png");
    let blank = render_png(path, (120, 40), |_| Ok(())).unwrap();
    let titled = render_png(path, (120, 40), |root| {
        root.draw(&Text::new("Fig. 4", (5, 5), font(20)))?;
        Ok(())
    })
    .unwrap();
    assert_ne!(blank, titled, "the text drew no pixels");
    let (_, rgb) = ropeline_vision::decode_png(&titled).unwrap();
    let inked = rgb.chunks(3).filter(|p| p[0] < 128).count();
    assert!(inked > 20, "only {inked} dark pixels for a 20 px title");
}

#[test]
fn strip_names_are_unique_and_safe() {
    let strips = [("L", "a"), ("S", "a"), ("S", "b/c"), ("S", "b/c"), ("", "x")];
    let names = figures::strip_file_names(strips.into_iter());
    assert_eq!(
        names,
        [
            "fig5_L.png",
            "fig5_S_a.png",
            "fig5_S_b_c.png",
            "fig5_S_b_c_2.png",
            "fig5_unnamed.png"
        ]
    );
}

/// Share of points whose nearest neighbour in the embedding has the same label.
fn neighbour_agreement(y: &[[f64; 2]], labels: &[usize]) -> f64 {
    let nearest = |i: usize| {
        (0..y.len())
            .filter(|&j| j != i)
            .min_by(|&a, &b| dist(y[i], y[a]).total_cmp(&dist(y[i], y[b])))
            .unwrap()
    };
    let agree = (0..y.len()).filter(|&i| labels[nearest(i)] == labels[i]).count();
    agree as f64 / y.len() as f64
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

#[test]
fn tsne_separates_two_clusters() {
    let (points, labels) = clusters(25, 42);
    let y = tsne(&points, 10.0, 400, 7);
    assert_eq!(y.len(), points.len());
    let agreement = neighbour_agreement(&y, &labels);
    assert!(agreement >= 0.95, "nearest-neighbour agreement {agreement}");
    // And the clusters are apart: their centres further than either's spread.
    let centre = |c: usize| {
        let pts: Vec<_> = y
            .iter()
            .zip(&labels)
            .filter(|(_, l)| **l == c)
            .map(|(p, _)| *p)
            .collect();
        let n = pts.len() as f64;
        [
            pts.iter().map(|p| p[0]).sum::<f64>() / n,
            pts.iter().map(|p| p[1]).sum::<f64>() / n,
        ]
    };
    let spread = y
        .iter()
        .zip(&labels)
        .map(|(p, &l)| dist(*p, centre(l)))
        .fold(0.0, f64::max);
    assert!(dist(centre(0), centre(1)) > spread, "clusters overlap");
}

#[test]
fn tsne_is_deterministic_for_a_seed() {
    let (points, _) = clusters(10, 5);
    let a = tsne(&points, 5.0, 200, 11);
    assert_eq!(a, tsne(&points, 5.0, 200, 11));
    assert_ne!(a, tsne(&points, 5.0, 200, 12));
}

#[test]
fn tsne_tolerates_degenerate_input() {
    assert!(tsne(&[], 30.0, 100, 0).is_empty());
    assert_eq!(tsne(&[vec![1.0]], 30.0, 100, 0), vec![[0.0, 0.0]]);
    let same = vec![vec![2.0_f32; 4]; 6];
    let odd = vec![
        vec![1.0],
        vec![f32::NAN, 3.0],
        vec![],
        vec![0.5, 0.5, 0.5],
        vec![f32::INFINITY],
    ];
    for points in [same, odd] {
        let y = tsne(&points, f64::NAN, 100, 3);
        assert_eq!(y.len(), points.len());
        assert!(y.iter().flatten().all(|v| v.is_finite()));
    }
}
