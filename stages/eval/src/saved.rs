//! The report's image inputs kept on disk beside `report.json` (Fig. 5's strips, Fig. 1's heat
//! maps, Fig. 2's features), so `ropeline report` can redraw every figure without running the
//! robot again. Images are PNG files; everything else is small JSON records.
//!
//! Layout under the directory: `strips/<n>/{strip.json, demo-<t>.png, robot-<t>.png}`,
//! `heatmaps/<n>/{heatmap.json, current.png, goal.png}`, `features.json`.

use std::path::{Path, PathBuf};

use ropeline_schemas::ImageSize;
use ropeline_vision::{decode_png, encode_png};
use serde::{Deserialize, Serialize};

use crate::results::{DrawnAction, ExecutionStrip, FeatureSample, PickHeatmap};

#[derive(Debug, thiserror::Error)]
pub enum SavedError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {reason}; rerun `ropeline eval` to write it again")]
    Bad { path: PathBuf, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SavedError + '_ {
    move |source| SavedError::Io {
        path: path.to_owned(),
        source,
    }
}

fn bad(path: &Path, reason: impl std::fmt::Display) -> SavedError {
    SavedError::Bad {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

/// Everything the report draws besides the numbers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReportImages {
    pub strips: Vec<ExecutionStrip>,
    pub heatmaps: Vec<PickHeatmap>,
    pub features: Vec<FeatureSample>,
}

#[derive(Serialize, Deserialize)]
struct StripRecord {
    shape: String,
    method: String,
    image_size: ImageSize,
    demo_images: usize,
    robot_images: usize,
    actions: Vec<DrawnAction>,
}

#[derive(Serialize, Deserialize)]
struct HeatmapRecord {
    title: String,
    image_size: ImageSize,
    pick_probs: Vec<f32>,
    chosen: DrawnAction,
}

#[derive(Serialize, Deserialize)]
struct FeatureRecord {
    label: String,
    features: Vec<f32>,
    thumbnail: Vec<u8>,
}

fn write_png(path: &Path, size: ImageSize, rgb: &[u8]) -> Result<(), SavedError> {
    let bytes = encode_png(size, rgb).map_err(|e| bad(path, e))?;
    std::fs::write(path, bytes).map_err(io(path))
}

fn read_png(path: &Path, size: ImageSize) -> Result<Vec<u8>, SavedError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let (got, rgb) = decode_png(&bytes).map_err(|e| bad(path, e))?;
    if got != size {
        return Err(bad(path, format!("image is {got}, the record says {size}")));
    }
    Ok(rgb)
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), SavedError> {
    let bytes = serde_json::to_vec(value).map_err(|e| bad(path, e))?;
    std::fs::write(path, bytes).map_err(io(path))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, SavedError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    serde_json::from_slice(&bytes).map_err(|e| bad(path, e))
}

/// Writes `images` under `dir` (replacing an earlier save there).
pub fn save(dir: &Path, images: &ReportImages) -> Result<(), SavedError> {
    for sub in ["strips", "heatmaps"] {
        let d = dir.join(sub);
        if d.exists() {
            std::fs::remove_dir_all(&d).map_err(io(&d))?;
        }
    }
    for (n, strip) in images.strips.iter().enumerate() {
        let d = dir.join("strips").join(n.to_string());
        std::fs::create_dir_all(&d).map_err(io(&d))?;
        for (t, rgb) in strip.demo_images.iter().enumerate() {
            write_png(&d.join(format!("demo-{t:03}.png")), strip.image_size, rgb)?;
        }
        for (t, rgb) in strip.robot_images.iter().enumerate() {
            write_png(&d.join(format!("robot-{t:03}.png")), strip.image_size, rgb)?;
        }
        let record = StripRecord {
            shape: strip.shape.clone(),
            method: strip.method.clone(),
            image_size: strip.image_size,
            demo_images: strip.demo_images.len(),
            robot_images: strip.robot_images.len(),
            actions: strip.actions.clone(),
        };
        write_json(&d.join("strip.json"), &record)?;
    }
    for (n, h) in images.heatmaps.iter().enumerate() {
        let d = dir.join("heatmaps").join(n.to_string());
        std::fs::create_dir_all(&d).map_err(io(&d))?;
        write_png(&d.join("current.png"), h.image_size, &h.image)?;
        write_png(&d.join("goal.png"), h.image_size, &h.goal)?;
        let record = HeatmapRecord {
            title: h.title.clone(),
            image_size: h.image_size,
            pick_probs: h.pick_probs.clone(),
            chosen: h.chosen,
        };
        write_json(&d.join("heatmap.json"), &record)?;
    }
    let features: Vec<FeatureRecord> = images
        .features
        .iter()
        .map(|f| FeatureRecord {
            label: f.label.clone(),
            features: f.features.clone(),
            thumbnail: f.thumbnail.clone(),
        })
        .collect();
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    write_json(&dir.join("features.json"), &features)
}

/// Numbered subfolders `0, 1, …` of `dir`, in order (none if `dir` is missing).
fn numbered(dir: &Path) -> Vec<PathBuf> {
    (0..)
        .map(|n| dir.join(n.to_string()))
        .take_while(|d| d.is_dir())
        .collect()
}

/// Reads what [`save`] wrote.
pub fn load(dir: &Path) -> Result<ReportImages, SavedError> {
    let mut images = ReportImages::default();
    for d in numbered(&dir.join("strips")) {
        let r: StripRecord = read_json(&d.join("strip.json"))?;
        let demo_images = (0..r.demo_images)
            .map(|t| read_png(&d.join(format!("demo-{t:03}.png")), r.image_size))
            .collect::<Result<_, _>>()?;
        let robot_images = (0..r.robot_images)
            .map(|t| read_png(&d.join(format!("robot-{t:03}.png")), r.image_size))
            .collect::<Result<_, _>>()?;
        images.strips.push(ExecutionStrip {
            shape: r.shape,
            method: r.method,
            image_size: r.image_size,
            demo_images,
            robot_images,
            actions: r.actions,
        });
    }
    for d in numbered(&dir.join("heatmaps")) {
        let r: HeatmapRecord = read_json(&d.join("heatmap.json"))?;
        images.heatmaps.push(PickHeatmap {
            title: r.title,
            image_size: r.image_size,
            image: read_png(&d.join("current.png"), r.image_size)?,
            goal: read_png(&d.join("goal.png"), r.image_size)?,
            pick_probs: r.pick_probs,
            chosen: r.chosen,
        });
    }
    let path = dir.join("features.json");
    if path.exists() {
        let records: Vec<FeatureRecord> = read_json(&path)?;
        images.features = records
            .into_iter()
            .map(|r| FeatureSample {
                label: r.label,
                features: r.features,
                thumbnail: r.thumbnail,
            })
            .collect();
    }
    Ok(images)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_schemas::PixelPoint;

    #[test]
    fn saved_images_load_back_equal() {
        let size = ImageSize::new(6, 4);
        let img = |v: u8| vec![v; 6 * 4 * 3];
        let arrow = DrawnAction {
            pick: PixelPoint { x: 1.0, y: 2.0 },
            drop: PixelPoint { x: 3.5, y: 1.0 },
        };
        let images = ReportImages {
            strips: vec![ExecutionStrip {
                shape: "L".into(),
                method: "inverse_model".into(),
                image_size: size,
                demo_images: vec![img(1), img(2)],
                robot_images: vec![img(3), img(4)],
                actions: vec![arrow],
            }],
            heatmaps: vec![PickHeatmap {
                title: "t".into(),
                image_size: size,
                image: img(5),
                goal: img(6),
                pick_probs: vec![0.25; 4],
                chosen: arrow,
            }],
            features: vec![FeatureSample {
                label: "a".into(),
                features: vec![0.5, -1.0],
                thumbnail: vec![7; 32 * 32 * 3],
            }],
        };
        let dir = tempfile::tempdir().unwrap();
        save(dir.path(), &images).unwrap();
        assert_eq!(load(dir.path()).unwrap(), images);
        // A save replaces the last one rather than mixing with it.
        save(dir.path(), &ReportImages::default()).unwrap();
        assert_eq!(load(dir.path()).unwrap(), ReportImages::default());
    }

    #[test]
    fn a_damaged_record_names_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("strips/0");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("strip.json"), b"{").unwrap();
        let e = load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("strip.json"), "{e}");
    }
}
