//! Reading the frames table for the frames a stage needs: the files streamed one at a time with
//! only the columns that locate and hold an image, so memory holds one store file's images
//! whatever the store's size. Export and shard building read frames through this.

use std::ops::ControlFlow;

use arrow::array::{Array, BinaryArray, RecordBatch, StringArray, UInt32Array};
use ropeline_schemas::ImageSize;
use ropeline_schemas::rows::{ColumnError, column};

use crate::error::StoreError;
use crate::manifest::FileEntry;
use crate::parquet_io::ScanOptions;
use crate::store::Snapshot;

/// The frames table's columns a frame reader needs.
const FRAME_COLUMNS: [&str; 5] = ["frame_id", "width", "height", "encoding", "image"];

/// Rows per batch: a few hundred images, so a batch is a few tens of MiB at most.
const FRAME_BATCH_ROWS: usize = 256;

/// A column of the frames table that is missing or of the wrong type.
#[derive(Debug, thiserror::Error)]
#[error("{source}")]
pub struct FrameColumnError {
    /// The column, one of the frames table's.
    pub column: &'static str,
    pub source: ColumnError,
}

/// One batch of the frames table, by the columns a frame reader needs.
pub struct FrameBatch<'b> {
    pub ids: &'b StringArray,
    pub width: &'b UInt32Array,
    pub height: &'b UInt32Array,
    pub encoding: &'b StringArray,
    pub image: &'b BinaryArray,
}

impl<'b> FrameBatch<'b> {
    fn of(batch: &'b RecordBatch) -> Result<Self, FrameColumnError> {
        fn get<'a, T: Array + 'static>(batch: &'a RecordBatch, name: &'static str) -> Result<&'a T, FrameColumnError> {
            column(batch, name).map_err(|source| FrameColumnError { column: name, source })
        }
        Ok(Self {
            ids: get(batch, "frame_id")?,
            width: get(batch, "width")?,
            height: get(batch, "height")?,
            encoding: get(batch, "encoding")?,
            image: get(batch, "image")?,
        })
    }

    /// Rows in the batch.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Row `i`'s frame id.
    pub fn id(&self, i: usize) -> &'b str {
        self.ids.value(i)
    }

    /// Row `i`'s image size.
    pub fn size(&self, i: usize) -> ImageSize {
        ImageSize::new(self.width.value(i), self.height.value(i))
    }

    /// Row `i`'s encoding (`rgb8`, `png`, `jpeg`).
    pub fn encoding(&self, i: usize) -> &'b str {
        self.encoding.value(i)
    }

    /// Row `i`'s image bytes, `None` where the image is null.
    pub fn image(&self, i: usize) -> Option<&'b [u8]> {
        (!self.image.is_null(i)).then(|| self.image.value(i))
    }
}

/// Streams `files` (frames table files, e.g. `manifest().files_of(Table::Frames)` in the order the
/// caller wants them read) file by file and hands every batch, with the file it came from, to
/// `visit`, until `visit` breaks (nothing more is wanted) or the files run out; no file after the
/// break is read.
pub fn scan_frames<'f, E>(
    snap: &Snapshot<'_>,
    files: impl IntoIterator<Item = &'f FileEntry>,
    mut visit: impl FnMut(&'f FileEntry, &FrameBatch<'_>) -> Result<ControlFlow<()>, E>,
) -> Result<(), E>
where
    E: From<StoreError> + From<FrameColumnError>,
{
    let opts = ScanOptions {
        columns: Some(FRAME_COLUMNS.iter().map(|s| s.to_string()).collect()),
        batch_size: FRAME_BATCH_ROWS,
    };
    for entry in files {
        for batch in snap.read_file(entry, &opts)? {
            if visit(entry, &FrameBatch::of(&batch)?)?.is_break() {
                return Ok(());
            }
        }
    }
    Ok(())
}
