//! Rope perception from camera images, shared by the collector, ingest and evaluation.
//!
//! [`segment`]: the rope mask of an RGB (and optionally depth) image by colour, configured per rope
//! and table preset, and the paper's reset threshold on the rope's pixel count; [`points`]: an
//! evenly spread, fixed-size point set of a mask; [`thumbnail`]: the paper's 32×32 RGB thumbnail;
//! [`tps_rpm`]: TPS-RPM registration and the paper's rope distance; [`codec`]: PNG and JPEG to
//! `rgb8` and back (every stage's one image codec); [`resize`]: the model's area-average resize;
//! [`folder`]: a person's folder of images, in file-name order; [`on_rope`]: decoding a pick class
//! onto the rope pixels of its cell.
//!
//! Its only I/O is [`folder`] reading image files; it knows nothing of Zenoh, MCAP or the store,
//! and does not depend on the simulator: it sees only pixels and points.

pub mod codec;
pub mod folder;
pub mod on_rope;
pub mod points;
pub mod resize;
pub mod segment;
pub mod thumbnail;
pub mod tps_rpm;

pub use codec::{
    CodecError, MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE, decode_frame, decode_image, decode_jpeg, decode_png, encode_png,
};
pub use folder::{FolderImage, ImageFileError, has_image_extension, image_files, read_image, read_image_folder};
pub use on_rope::PickDecoding;
pub use points::{DEFAULT_POINT_COUNT, sample_points};
pub use resize::{RESIZE_METHOD, resize_rgb};
pub use segment::{
    ColourRule, Range, RopeColour, RopeMask, SegmentConfig, TableColour, VisionError, reset_threshold_pixels, segment,
    segment_with_depth,
};
pub use thumbnail::{area_weights, thumbnail};
