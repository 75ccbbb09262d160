//! Rendering every figure into PNG bytes: the order and names of the figures, the embedded font,
//! and the plumbing shared by the plots ([`super::plots`]) and image panels ([`super::pictures`]).

use std::collections::HashMap;
use std::error::Error;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::{Figure, Rendered, ReportError, ReportInput, ReportJson, pictures, plots};

/// The drawing area every figure is drawn on: an `rgb8` buffer in memory.
pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// Plotters' errors are generic over the backend; the figures only report them as text.
pub(crate) type DrawResult<T> = Result<T, Box<dyn Error>>;

/// The font family every text uses, registered from the embedded DejaVu Sans.
pub(crate) const FONT: &str = "sans-serif";

/// Series colours (matplotlib's "tab10"), indexed by the method's position in the results.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Renders every figure the input has data for, in the paper's order (1, 2, 4, 5, 6).
pub(crate) fn render_all(
    report: &ReportJson,
    input: &ReportInput<'_>,
    out_dir: &Path,
) -> Result<Rendered, ReportError> {
    if !register_font() {
        return Err(ReportError::Font {
            path: out_dir.to_path_buf(),
        });
    }
    let mut out = Rendered {
        figures: Vec::new(),
        skipped: Vec::new(),
    };
    for (i, (record, heatmap)) in report.heatmaps.iter().zip(input.heatmaps).enumerate() {
        let file = format!("fig1_pick_heatmap_{i}.png");
        let png = pictures::pick_heatmap(&out_dir.join(&file), record, heatmap)?;
        out.figures.push(Figure {
            file,
            title: format!("Fig. 1: pick probabilities, {}", record.title),
            png,
        });
    }
    add_tsne(&mut out, report, input, out_dir)?;
    add_distance_curves(&mut out, report, out_dir)?;
    for (record, strip) in report.strips.iter().zip(input.strips) {
        let png = pictures::execution_strip(&out_dir.join(&record.file), record, strip)?;
        let title = format!("Fig. 5: shape {} imitated with {}", record.shape, record.method);
        out.figures.push(Figure {
            file: record.file.clone(),
            title,
            png,
        });
    }
    add_knot_table(&mut out, report, out_dir)?;
    Ok(out)
}

fn add_tsne(
    out: &mut Rendered,
    report: &ReportJson,
    input: &ReportInput<'_>,
    out_dir: &Path,
) -> Result<(), ReportError> {
    if report.tsne.is_empty() {
        out.skipped.push(format!(
            "Fig. 2 (t-SNE of image features) skipped: {} feature samples given, at least {} needed.",
            input.features.len(),
            super::MIN_TSNE_POINTS
        ));
        return Ok(());
    }
    let file = "fig2_tsne.png".to_string();
    let png = plots::tsne_thumbnails(&out_dir.join(&file), &report.tsne, input.features)?;
    out.figures.push(Figure {
        file,
        title: "Fig. 2: t-SNE of the model's image features".into(),
        png,
    });
    Ok(())
}

fn add_distance_curves(out: &mut Rendered, report: &ReportJson, out_dir: &Path) -> Result<(), ReportError> {
    let results = &report.results;
    if results.shapes.is_empty() {
        out.skipped
            .push("Fig. 4 (distance versus step) skipped: no shapes were evaluated.".into());
    } else {
        let file = "fig4_distance_vs_step.png".to_string();
        let rows = [plots::PanelRow {
            label: None,
            shapes: &results.shapes,
        }];
        let png = plots::distance_curves(&out_dir.join(&file), &rows, &results.methods)?;
        out.figures.push(Figure {
            file,
            title: "Fig. 4: TPS-RPM distance to the demonstration per step".into(),
            png,
        });
    }
    if results.generalisation.is_empty() {
        out.skipped
            .push("Generalisation figure skipped: no other rope or table was evaluated.".into());
        return Ok(());
    }
    let rows: Vec<plots::PanelRow<'_>> = results
        .generalisation
        .iter()
        .map(|g| plots::PanelRow {
            label: Some(&g.condition),
            shapes: &g.shapes,
        })
        .collect();
    let file = "fig4_generalisation.png".to_string();
    let png = plots::distance_curves(&out_dir.join(&file), &rows, &results.methods)?;
    out.figures.push(Figure {
        file,
        title: "Generalisation: distance per step on other ropes and tables".into(),
        png,
    });
    Ok(())
}

fn add_knot_table(out: &mut Rendered, report: &ReportJson, out_dir: &Path) -> Result<(), ReportError> {
    if report.results.knot.is_empty() {
        out.skipped
            .push("Fig. 6 (knot-tying success) skipped: no knot trials ran.".into());
        return Ok(());
    }
    let file = "fig6_knot_table.png".to_string();
    let png = plots::knot_table(&out_dir.join(&file), &report.results.knot)?;
    out.figures.push(Figure {
        file,
        title: "Fig. 6: knot-tying success per method".into(),
        png,
    });
    Ok(())
}

/// `fig5_<shape>.png`, or `fig5_<shape>_<method>.png` when several strips share a shape, with a
/// counter as the last resort; names are reduced to characters safe in any file system and URL.
pub(crate) fn strip_file_names<'a>(strips: impl Iterator<Item = (&'a str, &'a str)> + Clone) -> Vec<String> {
    let mut per_shape: HashMap<String, usize> = HashMap::new();
    for (shape, _) in strips.clone() {
        *per_shape.entry(safe_name(shape)).or_default() += 1;
    }
    let mut used: HashMap<String, usize> = HashMap::new();
    strips
        .map(|(shape, method)| {
            let shape = safe_name(shape);
            let stem = if per_shape[&shape] > 1 {
                format!("fig5_{shape}_{}", safe_name(method))
            } else {
                format!("fig5_{shape}")
            };
            let seen = used.entry(stem.clone()).or_default();
            *seen += 1;
            if *seen == 1 {
                format!("{stem}.png")
            } else {
                format!("{stem}_{seen}.png")
            }
        })
        .collect()
}

fn safe_name(s: &str) -> String {
    let name: String = s
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' })
        .collect();
    if name.is_empty() { "unnamed".into() } else { name }
}

/// Registers DejaVu Sans (regular and bold) once per process; false if plotters rejects it.
pub(crate) fn register_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        let regular = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let bold = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
        regular.is_ok() && bold.is_ok()
    })
}

/// The colour of a method: by its position in `methods`, so it is the same in every panel.
pub(crate) fn method_color(methods: &[String], method: &str) -> RGBColor {
    let index = methods.iter().position(|m| m == method).unwrap_or(methods.len());
    PALETTE[index % PALETTE.len()]
}

/// Draws into a white `width × height` canvas with `draw`, then encodes it as PNG.
pub(crate) fn render_png<F>(path: &Path, (width, height): (u32, u32), draw: F) -> Result<Vec<u8>, ReportError>
where
    F: FnOnce(&Area<'_>) -> DrawResult<()>,
{
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let drawn = draw(&root).and_then(|()| root.present().map_err(Into::into));
        drawn.map_err(|e| ReportError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    }
    encode_png(path, width, height, &buf)
}

fn encode_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, ReportError> {
    ropeline_shard::encode_png(width, height, rgb).map_err(|message| ReportError::Encode {
        path: path.to_path_buf(),
        message,
    })
}

/// A text style of the embedded font.
pub(crate) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().into()
}

/// A bold text style of the embedded font.
pub(crate) fn bold(size: u32) -> TextStyle<'static> {
    (FONT, size, FontStyle::Bold).into_font().into()
}
