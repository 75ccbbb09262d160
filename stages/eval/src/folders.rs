//! Demonstration folders on disk: a demonstration written as numbered PNG images with its
//! `demo.json` (shape, seed, true actions and states), and a user's demonstration read back as
//! the images of a folder (PNG or JPEG) in file-name order. Beside [`crate::saved`], the other
//! thing the evaluation keeps on disk.

use std::path::Path;

use ropeline_schemas::{Action, ImageSize, TablePoint};
use ropeline_sim::RopeState;
use ropeline_vision::{ImageFileError, encode_png};
use serde::{Deserialize, Serialize};

use crate::demonstrator::{DemoError, Demonstration, Shape};

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> DemoError + '_ {
    move |source| DemoError::Io {
        path: path.to_owned(),
        source,
    }
}

/// What `demo.json` holds beside the images.
#[derive(Debug, Serialize, Deserialize)]
pub struct DemoRecord {
    pub id: String,
    pub shape: Shape,
    pub seed: u64,
    pub image_size: ImageSize,
    /// The image files, in order.
    pub images: Vec<String>,
    pub actions: Vec<Action>,
    pub states: Vec<RopeState>,
    pub target: Vec<TablePoint>,
}

/// Writes `step-000.png`, `step-001.png`, … and `demo.json` (shape, seed, true actions and states)
/// into `dir`, creating it. A user's demonstration folder is the same without `demo.json`.
pub fn save_demo_folder(demo: &Demonstration, dir: &Path) -> Result<(), DemoError> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut names = Vec::new();
    for (t, rgb) in demo.images.iter().enumerate() {
        let name = format!("step-{t:03}.png");
        let path = dir.join(&name);
        let bytes = encode_png(demo.image_size, rgb).map_err(|e| DemoError::Image {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        std::fs::write(&path, bytes).map_err(io_err(&path))?;
        names.push(name);
    }
    let record = DemoRecord {
        id: demo.id.clone(),
        shape: demo.shape,
        seed: demo.seed,
        image_size: demo.image_size,
        images: names,
        actions: demo.actions.clone(),
        states: demo.states.clone(),
        target: demo.target.clone(),
    };
    let path = dir.join("demo.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&record)?).map_err(io_err(&path))?;
    Ok(())
}

/// Reads a user's demonstration: every `.png`, `.jpg` or `.jpeg` file of `dir` (not its
/// subfolders), in file-name order, decoded to `rgb8`. Other files (like `demo.json`) are ignored.
pub fn load_image_folder(dir: &Path) -> Result<Vec<(ImageSize, Vec<u8>)>, DemoError> {
    let images = ropeline_vision::read_image_folder(dir).map_err(|e| match e {
        ImageFileError::Io { path, source } => DemoError::Io { path, source },
        ImageFileError::Decode { path, source } => DemoError::Image {
            path,
            reason: source.to_string(),
        },
    })?;
    Ok(images.into_iter().map(|image| (image.size, image.rgb)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrator::{DemoConfig, demonstrate};

    fn cfg() -> DemoConfig {
        DemoConfig::default()
    }

    #[test]
    fn a_saved_folder_reads_back_as_the_same_images() {
        let cfg = DemoConfig { max_steps: 2, ..cfg() };
        let demo = demonstrate(Shape::L, 3, &cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        save_demo_folder(&demo, dir.path()).unwrap();
        std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
        let names: Vec<String> = {
            let mut v: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            v.sort();
            v
        };
        assert_eq!(
            names,
            ["demo.json", "notes.txt", "step-000.png", "step-001.png", "step-002.png"]
        );
        let loaded = load_image_folder(dir.path()).unwrap();
        assert_eq!(loaded.len(), demo.images.len());
        for ((size, rgb), want) in loaded.iter().zip(&demo.images) {
            assert_eq!(*size, demo.image_size);
            assert_eq!(rgb, want);
        }
        let record: DemoRecord = serde_json::from_slice(&std::fs::read(dir.path().join("demo.json")).unwrap()).unwrap();
        assert_eq!(
            (record.shape, record.seed, record.id.as_str()),
            (Shape::L, 3, "sim-L-3")
        );
        // JSON keeps floats to within an ulp or so.
        assert_eq!(record.actions.len(), demo.actions.len());
        for (r, a) in record.actions.iter().zip(&demo.actions) {
            assert!(r.pick().distance(a.pick()) < 1e-9 && (r.theta() - a.theta()).abs() < 1e-12);
            assert!((r.length_m() - a.length_m()).abs() < 1e-12);
        }
        assert_eq!(record.states.len(), demo.states.len());
        assert_eq!(record.images, ["step-000.png", "step-001.png", "step-002.png"]);
    }

    #[test]
    fn a_user_folder_is_read_in_name_order_and_bad_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let size = ImageSize::new(3, 2);
        for (name, shade) in [("b.png", 20u8), ("a.PNG", 10), ("c.png", 30)] {
            let rgb = vec![shade; 18];
            std::fs::write(dir.path().join(name), encode_png(size, &rgb).unwrap()).unwrap();
        }
        let loaded = load_image_folder(dir.path()).unwrap();
        let shades: Vec<u8> = loaded.iter().map(|(_, rgb)| rgb[0]).collect();
        assert_eq!(shades, [10, 20, 30]);
        std::fs::write(dir.path().join("d.jpg"), b"not a jpeg").unwrap();
        assert!(matches!(load_image_folder(dir.path()), Err(DemoError::Image { .. })));
        assert!(matches!(
            load_image_folder(&dir.path().join("missing")),
            Err(DemoError::Io { .. })
        ));
    }
}
