//! The goal buffer: images of ropes arranged by hand, identified by a hash of their pixels.
//!
//! On disk, `<root>/<id>/goal-000.png …` and `manifest.json` (id, image size, file names, one label
//! per image, and where the images came from). A saved buffer is never rewritten: the same content
//! has the same id, so saving it again is a no-op.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::ImageSize;
use ropeline_sim::{RopeWorld, SimConfig};
use ropeline_vision::{ImageFileError, encode_png};
use serde::{Deserialize, Serialize};

use crate::shapes::{self, ShapeKind};
use crate::{ActiveError, Result};

/// The manifest's file name in a buffer's directory.
pub const MANIFEST_FILE: &str = "manifest.json";
/// Draws per goal before giving up on arranging it.
const ATTEMPTS_PER_GOAL: usize = 40;

/// Where a buffer's images came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum GoalSource {
    /// Arranged in the simulator by [`GoalBuffer::generate`].
    Simulator {
        count: usize,
        seed: u64,
        config: Box<SimConfig>,
    },
    /// A user's folder of images, by [`GoalBuffer::from_folder`].
    Folder { path: String },
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalManifest {
    pub id: String,
    pub image_size: ImageSize,
    /// Image files, in buffer order.
    pub images: Vec<String>,
    /// What each image shows: the shape kind, or the user's file name.
    pub labels: Vec<String>,
    pub source: GoalSource,
    pub software_version: String,
}

/// A non-empty set of same-size `rgb8` goal images whose id is the hash of their pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalBuffer {
    id: String,
    image_size: ImageSize,
    images: Vec<Vec<u8>>,
    labels: Vec<String>,
    source: GoalSource,
}

impl GoalBuffer {
    /// Checks the images (non-empty, one size, whole buffers) and computes the id.
    fn new(image_size: ImageSize, images: Vec<Vec<u8>>, labels: Vec<String>, source: GoalSource) -> Result<Self> {
        if images.is_empty() {
            return Err(ActiveError::Empty(format!("{source:?}")));
        }
        let want = image_size.pixel_count() as usize * 3;
        if let Some(i) = images.iter().position(|im| im.len() != want) {
            return Err(ActiveError::Image {
                path: PathBuf::from(labels.get(i).cloned().unwrap_or_default()),
                reason: format!("has {} bytes, a {image_size} rgb8 image needs {want}", images[i].len()),
            });
        }
        let id = content_id(image_size, &images);
        Ok(Self {
            id,
            image_size,
            images,
            labels,
            source,
        })
    }

    /// `count` goals arranged by hand in the simulator of `config`: shapes in turn (curve, C, S,
    /// loop with a crossing), each drawn from `seed`, settled by the physics and rendered.
    pub fn generate(count: usize, seed: u64, config: &SimConfig) -> Result<Self> {
        let mut sim = config.clone();
        sim.rope.initial_bend_std_rad = 0.0;
        let mut world = RopeWorld::new(sim.clone(), seed)?;
        let straight = world.rope_state();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x60A1_B0FF_E125_EED5);
        let mut images = Vec::with_capacity(count);
        let mut labels = Vec::with_capacity(count);
        for index in 0..count {
            let kind = ShapeKind::ALL[index % ShapeKind::ALL.len()];
            arrange_one(&mut world, &sim, &straight, &mut rng, index, kind)?;
            images.push(world.render().rgb);
            labels.push(kind.name().to_owned());
        }
        let source = GoalSource::Simulator {
            count,
            seed,
            config: Box::new(config.clone()),
        };
        Self::new(world.image_size(), images, labels, source)
    }

    /// Every `.png`, `.jpg` or `.jpeg` file of `dir` (not its subfolders), in file-name order.
    pub fn from_folder(dir: &Path) -> Result<Self> {
        let files = ropeline_vision::image_files(dir).map_err(image_err)?;
        let mut size = None;
        let mut images = Vec::with_capacity(files.len());
        let mut labels = Vec::with_capacity(files.len());
        for path in &files {
            let (s, rgb) = decode_image(path)?;
            let want = *size.get_or_insert(s);
            if s != want {
                return Err(ActiveError::MixedSizes {
                    path: path.clone(),
                    got: s,
                    want,
                });
            }
            images.push(rgb);
            labels.push(file_name(path));
        }
        let Some(size) = size else {
            return Err(ActiveError::Empty(dir.display().to_string()));
        };
        let source = GoalSource::Folder {
            path: dir.display().to_string(),
        };
        Self::new(size, images, labels, source)
    }

    /// Writes the buffer under `root/<id>/` unless it is already there; returns that directory.
    /// The files go to a temporary directory renamed into place, so a crash leaves no half buffer.
    pub fn save(&self, root: &Path) -> Result<PathBuf> {
        let dir = root.join(&self.id);
        if dir.join(MANIFEST_FILE).is_file() {
            return Ok(dir);
        }
        let tmp = root.join(format!(".tmp-{}-{}", self.id, std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
        let mut names = Vec::with_capacity(self.images.len());
        for (i, rgb) in self.images.iter().enumerate() {
            let name = format!("goal-{i:03}.png");
            let path = tmp.join(&name);
            let bytes = encode_png(self.image_size, rgb).map_err(|e| ActiveError::Image {
                path: path.clone(),
                reason: e.to_string(),
            })?;
            std::fs::write(&path, bytes).map_err(io(&path))?;
            names.push(name);
        }
        let manifest = self.manifest(names);
        let path = tmp.join(MANIFEST_FILE);
        let json = serde_json::to_vec_pretty(&manifest).map_err(|e| manifest_err(&path, e))?;
        std::fs::write(&path, json).map_err(io(&path))?;
        match std::fs::rename(&tmp, &dir) {
            Ok(()) => Ok(dir),
            // Another process saved the same content first.
            Err(_) if dir.join(MANIFEST_FILE).is_file() => {
                let _ = std::fs::remove_dir_all(&tmp);
                Ok(dir)
            }
            Err(e) => Err(io(&dir)(e)),
        }
    }

    /// Reads a saved buffer and checks its images still hash to its id.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(MANIFEST_FILE);
        let bytes = std::fs::read(&path).map_err(io(&path))?;
        let m: GoalManifest = serde_json::from_slice(&bytes).map_err(|e| manifest_err(&path, e))?;
        let mut images = Vec::with_capacity(m.images.len());
        for name in &m.images {
            let (size, rgb) = decode_image(&dir.join(name))?;
            if size != m.image_size {
                return Err(ActiveError::MixedSizes {
                    path: dir.join(name),
                    got: size,
                    want: m.image_size,
                });
            }
            images.push(rgb);
        }
        let buffer = Self::new(m.image_size, images, m.labels, m.source)?;
        if buffer.id != m.id {
            return Err(manifest_err(
                &path,
                format!(
                    "its images hash to {}, not to its id {}; the files were changed",
                    buffer.id, m.id
                ),
            ));
        }
        Ok(buffer)
    }

    /// The saved buffer under `root` that came from `source`, if any (generation is deterministic,
    /// so a simulator buffer is generated once and found again by its source).
    pub fn find(root: &Path, source: &GoalSource) -> Result<Option<Self>> {
        let Ok(entries) = std::fs::read_dir(root) else {
            return Ok(None);
        };
        let mut dirs: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        dirs.sort();
        for dir in dirs {
            let path = dir.join(MANIFEST_FILE);
            let Ok(bytes) = std::fs::read(&path) else { continue };
            let Ok(m) = serde_json::from_slice::<GoalManifest>(&bytes) else {
                continue;
            };
            if &m.source == source {
                return Self::load(&dir).map(Some);
            }
        }
        Ok(None)
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    pub fn image_size(&self) -> ImageSize {
        self.image_size
    }

    /// The `rgb8` images, in buffer order.
    pub fn images(&self) -> &[Vec<u8>] {
        &self.images
    }

    pub fn labels(&self) -> &[String] {
        &self.labels
    }

    pub fn source(&self) -> &GoalSource {
        &self.source
    }

    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// Always false: a buffer holds at least one image.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    fn manifest(&self, images: Vec<String>) -> GoalManifest {
        GoalManifest {
            id: self.id.clone(),
            image_size: self.image_size,
            images,
            labels: self.labels.clone(),
            source: self.source.clone(),
            software_version: format!("ropeline-active {}", env!("CARGO_PKG_VERSION")),
        }
    }
}

/// Sets the world's rope to a fresh arrangement of `kind`, retrying draws that do not fit or that
/// the physics rejects.
fn arrange_one(
    world: &mut RopeWorld,
    sim: &SimConfig,
    straight: &ropeline_sim::RopeState,
    rng: &mut ChaCha8Rng,
    index: usize,
    kind: ShapeKind,
) -> Result<()> {
    let mut last = String::from("no draw fit in the camera's view");
    for _ in 0..ATTEMPTS_PER_GOAL {
        let Some(state) = shapes::arrange(kind, sim, straight, rng) else {
            continue;
        };
        match world.set_rope_state(&state) {
            Ok(()) => return Ok(()),
            Err(e) => last = e.to_string(),
        }
    }
    Err(ActiveError::Arrange {
        index,
        kind,
        attempts: ATTEMPTS_PER_GOAL,
        last,
    })
}

/// The first 16 bytes of BLAKE3 over the size and the pixels, as hex.
fn content_id(size: ImageSize, images: &[Vec<u8>]) -> String {
    let mut h = blake3::Hasher::new();
    h.update(b"ropeline goal buffer v1");
    h.update(&size.width.to_le_bytes());
    h.update(&size.height.to_le_bytes());
    h.update(&(images.len() as u64).to_le_bytes());
    for im in images {
        h.update(im);
    }
    h.finalize().to_hex()[..32].to_string()
}

/// Decodes a PNG or JPEG file to `rgb8` with the vision crate's codecs; errors name the file.
fn decode_image(path: &Path) -> Result<(ImageSize, Vec<u8>)> {
    ropeline_vision::read_image(path).map_err(image_err)
}

fn image_err(e: ImageFileError) -> ActiveError {
    match e {
        ImageFileError::Io { path, source } => ActiveError::Io { path, source },
        ImageFileError::Decode { path, source } => ActiveError::Image {
            path,
            reason: source.to_string(),
        },
    }
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ActiveError + '_ {
    move |source| ActiveError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn manifest_err(path: &Path, reason: impl ToString) -> ActiveError {
    ActiveError::Manifest {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SimConfig {
        let mut c = SimConfig::default();
        c.camera.width_px = 64;
        c.camera.height_px = 64;
        c
    }

    #[test]
    fn generation_is_deterministic_and_round_trips_through_disk() {
        let a = GoalBuffer::generate(4, 7, &small()).unwrap();
        let b = GoalBuffer::generate(4, 7, &small()).unwrap();
        assert_eq!(a.id(), b.id());
        assert_eq!(a.len(), 4);
        assert_eq!(a.labels(), ["curve", "c_shape", "s_shape", "loop"]);
        assert_ne!(a.images()[0], a.images()[3], "different shapes render differently");
        let root = tempfile::tempdir().unwrap();
        let dir = a.save(root.path()).unwrap();
        assert_eq!(dir, root.path().join(a.id()));
        assert_eq!(a.save(root.path()).unwrap(), dir, "saving again is a no-op");
        assert_eq!(GoalBuffer::load(&dir).unwrap(), a);
        assert_eq!(GoalBuffer::find(root.path(), a.source()).unwrap().as_ref(), Some(&a));
        let other = GoalSource::Simulator {
            count: 4,
            seed: 8,
            config: Box::new(small()),
        };
        assert!(GoalBuffer::find(root.path(), &other).unwrap().is_none());
    }

    #[test]
    fn user_folders_are_read_and_bad_files_are_named() {
        let a = GoalBuffer::generate(2, 1, &small()).unwrap();
        let root = tempfile::tempdir().unwrap();
        let dir = a.save(root.path()).unwrap();
        let folder = GoalBuffer::from_folder(&dir).unwrap();
        assert_eq!(folder.images(), a.images());
        assert_eq!(folder.id(), a.id(), "the id depends on the pixels only");
        std::fs::write(dir.join("zz-bad.png"), b"not a png").unwrap();
        let err = GoalBuffer::from_folder(&dir).unwrap_err().to_string();
        assert!(err.contains("zz-bad.png"), "{err}");
        let empty = tempfile::tempdir().unwrap();
        assert!(matches!(
            GoalBuffer::from_folder(empty.path()),
            Err(ActiveError::Empty(_))
        ));
    }
}
