//! Folders of images a person hands over (a demonstration, a goal buffer): the PNG and JPEG files
//! directly in a folder, in file-name order, decoded to `rgb8`. Errors name the file.

use std::path::{Path, PathBuf};

use ropeline_schemas::ImageSize;

use crate::codec::{CodecError, decode_image};

/// Why a folder or one of its images could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ImageFileError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Decode { path: PathBuf, source: CodecError },
}

impl ImageFileError {
    /// The file or folder the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Io { path, .. } | Self::Decode { path, .. } => path,
        }
    }
}

/// One decoded image of a folder.
#[derive(Debug, Clone, PartialEq)]
pub struct FolderImage {
    pub path: PathBuf,
    pub size: ImageSize,
    /// `rgb8` pixels, row-major.
    pub rgb: Vec<u8>,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ImageFileError + '_ {
    move |source| ImageFileError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Whether `path` is named like an image this crate reads: `.png`, `.jpg` or `.jpeg`, any case.
pub fn has_image_extension(path: &Path) -> bool {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg"))
}

/// The image files directly in `dir` (not its subfolders), sorted by file name. Other files (a
/// `manifest.json`, say) are left out.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>, ImageFileError> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io(dir))? {
        let path = entry.map_err(io(dir))?.path();
        if path.is_file() && has_image_extension(&path) {
            files.push(path);
        }
    }
    files.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(files)
}

/// Reads and decodes one PNG or JPEG file (told apart by its bytes) to `rgb8`.
pub fn read_image(path: &Path) -> Result<(ImageSize, Vec<u8>), ImageFileError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    decode_image(&bytes).map_err(|source| ImageFileError::Decode {
        path: path.to_path_buf(),
        source,
    })
}

/// Every image of [`image_files`]`(dir)`, decoded, in file-name order.
pub fn read_image_folder(dir: &Path) -> Result<Vec<FolderImage>, ImageFileError> {
    image_files(dir)?
        .into_iter()
        .map(|path| {
            let (size, rgb) = read_image(&path)?;
            Ok(FolderImage { path, size, rgb })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::encode_png;

    #[test]
    fn a_folder_is_read_in_name_order_skipping_other_files() {
        let dir = tempfile::tempdir().unwrap();
        let size = ImageSize::new(2, 1);
        for (name, value) in [("b.PNG", 20u8), ("a.png", 10), ("c.png", 30)] {
            std::fs::write(dir.path().join(name), encode_png(size, &[value; 6]).unwrap()).unwrap();
        }
        std::fs::write(dir.path().join("manifest.json"), b"{}").unwrap();
        std::fs::create_dir(dir.path().join("sub.png")).unwrap();
        let images = read_image_folder(dir.path()).unwrap();
        let names: Vec<_> = images.iter().map(|i| i.path.file_name().unwrap().to_owned()).collect();
        assert_eq!(names, ["a.png", "b.PNG", "c.png"]);
        assert_eq!(images.iter().map(|i| i.rgb[0]).collect::<Vec<_>>(), [10, 20, 30]);
        assert!(images.iter().all(|i| i.size == size));
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("zz-bad.jpg");
        std::fs::write(&bad, b"not an image").unwrap();
        let err = read_image_folder(dir.path()).unwrap_err();
        assert_eq!(err.path(), bad);
        assert!(err.to_string().contains("zz-bad.jpg"), "{err}");
        let missing = dir.path().join("missing");
        assert!(matches!(read_image_folder(&missing), Err(ImageFileError::Io { .. })));
    }
}
