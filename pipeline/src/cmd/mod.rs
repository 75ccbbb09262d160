//! One module per subcommand: argument parsing and wiring only; the work is in the stages.

pub mod collect;
pub mod index;
pub mod ingest;
pub mod shard;
pub mod sim;
pub mod store;
pub mod train;

use std::path::Path;

use anyhow::{Context, Result, bail};
use ropeline_schemas::ImageSize;

/// Decodes a PNG file a person gave on the command line to `rgb8`.
pub fn read_png_rgb(path: &Path) -> Result<(ImageSize, Vec<u8>)> {
    let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .with_context(|| format!("reading PNG {}", path.display()))?;
    let mut buf = vec![0; reader.output_buffer_size().context("PNG too large")?];
    let info = reader
        .next_frame(&mut buf)
        .with_context(|| format!("decoding PNG {}", path.display()))?;
    let px = &buf[..info.buffer_size()];
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => px.to_vec(),
        png::ColorType::Rgba => px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => px.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => px.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => bail!("{}: indexed PNG was not expanded", path.display()),
    };
    Ok((ImageSize::new(info.width, info.height), rgb))
}
