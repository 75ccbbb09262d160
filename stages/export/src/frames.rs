//! The frames pass: every exported transition's before image, as PNG bytes, in a spill file
//! beside the export, with the per-channel image statistics. The frames table is streamed file
//! by file (memory holds one store file and a few decoded images at a time); the data files are
//! then written in index order from the spill file.
//!
//! PNG frames that are already 8-bit RGB are copied byte for byte; every other frame (raw `rgb8`
//! as the robot logs it, JPEG, PNG with alpha, grey or 16-bit samples) is decoded and encoded
//! as 8-bit RGB PNG, the image LeRobot's `image` feature holds.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use ropeline_schemas::{ImageSize, Table};
use ropeline_store::Snapshot;
use ropeline_store::frames::scan_frames;

use crate::error::{ExportError, Result, io};
use crate::plan::Plan;
use crate::stats::ChannelStats;

/// Where one frame's PNG lies in the spill file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Slot {
    pub(crate) offset: u64,
    pub(crate) len: u64,
}

/// The exported images: one slot per global index, in a spill file deleted on drop.
#[derive(Debug)]
pub(crate) struct Images {
    pub(crate) size: ImageSize,
    pub(crate) slots: Vec<Slot>,
    pub(crate) stats: ChannelStats,
    file: File,
    path: PathBuf,
}

impl Images {
    /// The PNG bytes of global index `index`.
    pub(crate) fn png(&self, index: u64) -> Result<Vec<u8>> {
        let slot = usize::try_from(index)
            .ok()
            .and_then(|i| self.slots.get(i))
            .copied()
            .unwrap_or_default();
        let len =
            usize::try_from(slot.len).map_err(|_| ExportError::Options("a frame over the address space".into()))?;
        let mut buf = vec![0u8; len];
        self.file.read_exact_at(&mut buf, slot.offset).map_err(io(&self.path))?;
        Ok(buf)
    }
}

impl Drop for Images {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether `bytes` is a PNG of 8-bit RGB samples, not interlaced (its IHDR says so).
fn is_rgb8_png(bytes: &[u8]) -> bool {
    const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    // Signature (8), IHDR length (4) and type (4), width (4), height (4), depth, colour type,
    // compression, filter, interlace.
    bytes.len() > 29
        && bytes.starts_with(SIGNATURE)
        && &bytes[12..16] == b"IHDR"
        && bytes[24] == 8
        && bytes[25] == 2
        && bytes[28] == 0
}

/// One frame made ready: its PNG bytes and statistics.
fn prepare(encoding: &str, size: ImageSize, bytes: &[u8]) -> std::result::Result<(Vec<u8>, ChannelStats), String> {
    let rgb = ropeline_vision::decode_frame(encoding, size, bytes).map_err(|e| e.to_string())?;
    let stats = ChannelStats::of_image(&rgb);
    let png = if encoding == "png" && is_rgb8_png(bytes) {
        bytes.to_vec()
    } else {
        ropeline_vision::encode_png(size, &rgb).map_err(|e| e.to_string())?
    };
    Ok((png, stats))
}

/// Frames decoded at once: bounds the memory of decoded images.
const PARALLEL_FRAMES: usize = 8;

/// Writes the before image of every step of `plan` into the spill file at `path`.
pub(crate) fn spill(snap: &Snapshot<'_>, plan: &Plan, path: &Path) -> Result<Images> {
    // frame id -> the global indices (rows) that show it, and the first transition naming it.
    let mut wanted: HashMap<&str, (Vec<u64>, &str)> = HashMap::new();
    for e in &plan.episodes {
        for (i, s) in e.steps.iter().enumerate() {
            wanted
                .entry(s.before_frame_id.as_str())
                .or_insert_with(|| (Vec::new(), s.transition_id.as_str()))
                .0
                .push(e.from + i as u64);
        }
    }
    let file = File::options()
        .create_new(true)
        .read(true)
        .write(true)
        .open(path)
        .map_err(io(path))?;
    let mut out = BufWriter::with_capacity(1 << 20, file.try_clone().map_err(io(path))?);
    let mut slots = vec![Slot::default(); usize::try_from(plan.total_frames).unwrap_or(usize::MAX)];
    let mut stats = ChannelStats::default();
    let mut size: Option<(ImageSize, String)> = None;
    let mut offset = 0u64;
    let files = snap.manifest().files_of(Table::Frames);
    if !wanted.is_empty() {
        scan_frames(snap, files, |entry, b| -> Result<ControlFlow<()>> {
            let todo: Vec<usize> = (0..b.len()).filter(|&i| wanted.contains_key(b.id(i))).collect();
            for chunk in todo.chunks(PARALLEL_FRAMES) {
                let ready: Vec<_> = chunk
                    .par_iter()
                    .map(|&i| {
                        let fsize = b.size(i);
                        let r = match b.image(i) {
                            None => Err("the image is null".to_owned()),
                            Some(bytes) => prepare(b.encoding(i), fsize, bytes),
                        };
                        (i, fsize, r)
                    })
                    .collect();
                for (i, fsize, r) in ready {
                    let id = b.id(i);
                    // A frame id twice in the table: the first copy read is the one exported.
                    let Some((rows, _)) = wanted.remove(id) else { continue };
                    let (png, one) = r.map_err(|reason| ExportError::Frame {
                        frame: id.to_owned(),
                        file: entry.path.clone(),
                        reason,
                    })?;
                    match &size {
                        None => size = Some((fsize, id.to_owned())),
                        Some((want, first)) if *want != fsize => {
                            return Err(ExportError::MixedSizes {
                                first: first.clone(),
                                want: format!("{}x{}", want.width, want.height),
                                frame: id.to_owned(),
                                got: format!("{}x{}", fsize.width, fsize.height),
                            });
                        }
                        Some(_) => {}
                    }
                    out.write_all(&png).map_err(io(path))?;
                    let slot = Slot {
                        offset,
                        len: png.len() as u64,
                    };
                    offset += slot.len;
                    for &row in &rows {
                        if let Some(s) = usize::try_from(row).ok().and_then(|r| slots.get_mut(r)) {
                            *s = slot;
                        }
                    }
                    stats.add(&one, rows.len() as u64);
                }
            }
            Ok(if wanted.is_empty() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            })
        })?;
    }
    if let Some((frame, (_, transition))) = wanted.iter().min_by_key(|(f, _)| **f) {
        return Err(ExportError::MissingFrame {
            snapshot: snap.id(),
            transition: (*transition).to_owned(),
            frame: (*frame).to_owned(),
        });
    }
    out.flush().map_err(io(path))?;
    drop(out);
    let Some((size, _)) = size else {
        return Err(ExportError::Empty(snap.id()));
    };
    Ok(Images {
        size,
        slots,
        stats,
        file,
        path: path.to_owned(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rgb8_pngs_are_kept_and_everything_else_is_encoded_as_rgb8_png() {
        let size = ImageSize::new(3, 2);
        let rgb: Vec<u8> = (0..18).map(|i| i * 13).collect();
        let png = ropeline_vision::encode_png(size, &rgb).unwrap();
        assert!(is_rgb8_png(&png));
        let (kept, stats) = prepare("png", size, &png).unwrap();
        assert_eq!(kept, png);
        assert_eq!(stats, ChannelStats::of_image(&rgb));
        let (encoded, _) = prepare("rgb8", size, &rgb).unwrap();
        assert_eq!(ropeline_vision::decode_png(&encoded).unwrap(), (size, rgb.clone()));
        // A grey PNG is not what the feature holds: it is decoded and re-encoded.
        let mut grey = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut grey, 3, 2);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Eight);
            enc.write_header()
                .unwrap()
                .write_image_data(&[0, 50, 100, 150, 200, 250])
                .unwrap();
        }
        assert!(!is_rgb8_png(&grey));
        let (re, _) = prepare("png", size, &grey).unwrap();
        assert!(is_rgb8_png(&re));
        assert!(prepare("rgb8", size, &rgb[..17]).is_err());
    }
}
