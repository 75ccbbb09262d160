//! Arrow schemas of the episode store's tables, each with its version.
//!
//! Every column carries a `doc` entry in its field metadata (unit, range, coordinate frame), so
//! the documentation travels inside every Parquet file. Partition columns (`round`) are part of the
//! logical schema but not of the files: as in any Hive-partitioned table they live in the path
//! (`transitions/round=0/part-….parquet`), which is how DuckDB, Polars, pyarrow and Spark expect
//! them.

use std::collections::HashMap;
use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use serde::{Deserialize, Serialize};

/// Schema metadata key naming the table.
pub const TABLE_KEY: &str = "ropeline.table";
/// Schema metadata key holding the table's schema version.
pub const VERSION_KEY: &str = "ropeline.schema_version";
/// Field metadata key holding a column's documentation.
pub const DOC_KEY: &str = "doc";
/// Side of the square RGB thumbnail the nearest-neighbour baseline compares (the paper's 32×32).
pub const THUMBNAIL_SIDE: usize = 32;
/// Bytes of one thumbnail: 32 × 32 pixels × 3 channels, row-major, RGB.
pub const THUMBNAIL_BYTES: usize = THUMBNAIL_SIDE * THUMBNAIL_SIDE * 3;

/// The store's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Table {
    Episodes,
    Transitions,
    Frames,
}

impl Table {
    pub const ALL: [Table; 3] = [Table::Episodes, Table::Transitions, Table::Frames];

    pub fn name(self) -> &'static str {
        match self {
            Table::Episodes => "episodes",
            Table::Transitions => "transitions",
            Table::Frames => "frames",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The current version of this table's schema.
    pub fn version(self) -> u32 {
        match self {
            Table::Episodes => 1,
            // 2: `slipped` added (files of version 1 lack it; readers fill in `false`).
            Table::Transitions => 2,
            Table::Frames => 1,
        }
    }

    /// Schema versions this build of ropeline can read.
    pub fn readable_versions(self) -> std::ops::RangeInclusive<u32> {
        1..=self.version()
    }

    /// Columns encoded in the directory path rather than in the files.
    pub fn partition_columns(self) -> &'static [&'static str] {
        &["round"]
    }

    /// Columns holding large opaque bytes: written without dictionary encoding or statistics.
    pub fn blob_columns(self) -> &'static [&'static str] {
        match self {
            Table::Frames => &["image", "depth", "mask", "thumbnail"],
            _ => &[],
        }
    }

    /// Columns added after this table's first schema version, oldest first. Files written at an
    /// earlier version lack them; readers fill each in with its default, so old stores read on.
    pub fn added_columns(self) -> &'static [AddedColumn] {
        match self {
            Table::Transitions => &TRANSITIONS_ADDED,
            Table::Episodes | Table::Frames => &[],
        }
    }

    /// The column `name` if it was added after version 1 (see [`added_columns`](Self::added_columns)).
    pub fn added_column(self, name: &str) -> Option<&'static AddedColumn> {
        self.added_columns().iter().find(|c| c.name == name)
    }

    /// The schema of Parquet files written at schema `version`: today's file schema without the
    /// columns added after it. `store check` compares each file with the schema of its version.
    pub fn file_schema_at(self, version: u32) -> SchemaRef {
        let current = self.file_schema();
        let fields: Vec<Field> = current
            .fields()
            .iter()
            .filter(|f| self.added_column(f.name()).is_none_or(|c| c.since_version <= version))
            .map(|f| f.as_ref().clone())
            .collect();
        let mut metadata = self.metadata();
        metadata.insert(VERSION_KEY.to_string(), version.to_string());
        Arc::new(Schema::new_with_metadata(fields, metadata))
    }

    /// The full logical schema, partition columns included.
    pub fn schema(self) -> SchemaRef {
        let fields = match self {
            Table::Episodes => episodes_fields(),
            Table::Transitions => transitions_fields(),
            Table::Frames => frames_fields(),
        };
        Arc::new(Schema::new_with_metadata(fields, self.metadata()))
    }

    /// The schema of the Parquet files: the logical schema without the partition columns.
    pub fn file_schema(self) -> SchemaRef {
        let full = self.schema();
        let fields: Vec<Field> = full
            .fields()
            .iter()
            .filter(|f| !self.partition_columns().contains(&f.name().as_str()))
            .map(|f| f.as_ref().clone())
            .collect();
        Arc::new(Schema::new_with_metadata(fields, self.metadata()))
    }

    fn metadata(self) -> HashMap<String, String> {
        HashMap::from([
            (TABLE_KEY.to_string(), self.name().to_string()),
            (VERSION_KEY.to_string(), self.version().to_string()),
        ])
    }
}

impl std::fmt::Display for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A column a table gained after its first schema version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AddedColumn {
    pub name: &'static str,
    /// The first schema version whose files carry the column.
    pub since_version: u32,
    /// The value rows of older files read as.
    pub default: ColumnDefault,
}

/// The value an [`AddedColumn`] takes in rows written before it existed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnDefault {
    Bool(bool),
}

impl ColumnDefault {
    /// The Arrow type of the default (the column's type).
    pub fn data_type(self) -> DataType {
        match self {
            ColumnDefault::Bool(_) => DataType::Boolean,
        }
    }

    /// A column of `rows` copies of the default, for a file that lacks the column.
    pub fn array(self, rows: usize) -> ArrayRef {
        match self {
            ColumnDefault::Bool(v) => Arc::new(BooleanArray::from(vec![v; rows])),
        }
    }
}

const TRANSITIONS_ADDED: [AddedColumn; 1] = [AddedColumn {
    name: "slipped",
    since_version: 2,
    default: ColumnDefault::Bool(false),
}];

/// The data-quality flag columns of `transitions` (boolean, `true` = the transition is suspect).
/// `episodes.flagged_transitions` counts transitions with any of them set.
pub const TRANSITION_QUALITY_FLAGS: [&str; 5] = [
    "pick_missed_rope",
    "barely_moved",
    "rope_left_workspace",
    "frozen_frame",
    "slipped",
];

fn col(name: &str, ty: DataType, nullable: bool, doc: &str) -> Field {
    Field::new(name, ty, nullable).with_metadata(HashMap::from([(DOC_KEY.to_string(), doc.to_string())]))
}

fn round_col() -> Field {
    col(
        "round",
        DataType::UInt32,
        false,
        "Collection round: 0 for the initial random collection, k for the k-th active round. Hive partition key (in the path, not the file).",
    )
}

fn episodes_fields() -> Vec<Field> {
    use DataType::*;
    vec![
        col(
            "episode_id",
            Utf8,
            false,
            "Stable id: '<first 16 hex of source_file_hash>-e<index, 5 digits>'.",
        ),
        round_col(),
        col(
            "source",
            Utf8,
            false,
            "How the actions were chosen: 'random', 'active' or 'demo'.",
        ),
        col(
            "split",
            Utf8,
            false,
            "'train' or 'val', decided by hashing episode_id; never changes when data is added.",
        ),
        col(
            "source_file_hash",
            Utf8,
            false,
            "BLAKE3 of the raw MCAP file, 64 lowercase hex digits.",
        ),
        col(
            "source_file_name",
            Utf8,
            false,
            "File name of the raw log when ingested (informational; the hash is the identity).",
        ),
        col(
            "episode_index",
            UInt32,
            false,
            "Index of the episode within its source file, from 0.",
        ),
        col(
            "started_at_ns",
            Int64,
            false,
            "Robot time of the episode's first message, ns since the Unix epoch.",
        ),
        col(
            "ended_at_ns",
            Int64,
            false,
            "Robot time of the episode's last message, ns since the Unix epoch.",
        ),
        col(
            "transition_count",
            UInt32,
            false,
            "Number of transitions (executed actions) in the episode.",
        ),
        col(
            "frames_not_copied",
            UInt64,
            false,
            "Camera frames of the episode that belong to no transition and stay only in the raw log.",
        ),
        col(
            "ended_by",
            Utf8,
            false,
            "'reset' if a reset closed the episode, 'end_of_log' otherwise.",
        ),
        col(
            "robot",
            Utf8,
            false,
            "Robot name from the log's metadata ('ropeline-sim' for the simulator).",
        ),
        col(
            "rope_preset",
            Utf8,
            true,
            "Rope preset from the log's metadata, if any ('red', 'white_jute', 'black_cotton').",
        ),
        col(
            "table_preset",
            Utf8,
            true,
            "Table preset from the log's metadata, if any ('green', 'white').",
        ),
        col("seed", UInt64, true, "Collector seed from the log's metadata, if any."),
        col(
            "calibration_json",
            Utf8,
            false,
            "The camera calibration (schemas::CameraCalibration) as JSON: pixels <-> table metres.",
        ),
        col(
            "flagged_transitions",
            UInt32,
            false,
            "Transitions of this episode with at least one data-quality flag set.",
        ),
    ]
}

fn transitions_fields() -> Vec<Field> {
    use DataType::*;
    vec![
        col(
            "transition_id",
            Utf8,
            false,
            "Stable id: '<episode_id>-t<step, 5 digits>'.",
        ),
        col(
            "episode_id",
            Utf8,
            false,
            "The episode this transition belongs to (episodes.episode_id).",
        ),
        round_col(),
        col("step", UInt32, false, "Index of the action within its episode, from 0."),
        col(
            "action_id",
            UInt64,
            false,
            "The robot's id of the action request (unique within the source log).",
        ),
        col(
            "source",
            Utf8,
            false,
            "How the action was chosen: 'random', 'active' or 'demo'.",
        ),
        col("split", Utf8, false, "'train' or 'val', the episode's split."),
        col(
            "before_frame_id",
            Utf8,
            false,
            "Last camera frame before the action started (frames.frame_id).",
        ),
        col(
            "after_frame_id",
            Utf8,
            false,
            "First camera frame after the rope settled (frames.frame_id).",
        ),
        col(
            "image_width",
            UInt32,
            false,
            "Width in pixels of the image the pixel coordinates refer to.",
        ),
        col(
            "image_height",
            UInt32,
            false,
            "Height in pixels of the image the pixel coordinates refer to.",
        ),
        col(
            "pick_px_x",
            Float32,
            false,
            "Pick point x, pixels in the camera image, [0, image_width), right-positive.",
        ),
        col(
            "pick_px_y",
            Float32,
            false,
            "Pick point y, pixels in the camera image, [0, image_height), down-positive.",
        ),
        col(
            "drop_px_x",
            Float32,
            false,
            "Drop point x, pixels in the camera image (may lie outside the image).",
        ),
        col(
            "drop_px_y",
            Float32,
            false,
            "Drop point y, pixels in the camera image (may lie outside the image).",
        ),
        col(
            "pick_m_x",
            Float64,
            false,
            "Pick point x, metres on the table plane, table frame (origin at image centre, +x right).",
        ),
        col(
            "pick_m_y",
            Float64,
            false,
            "Pick point y, metres on the table plane, table frame (+y toward the image top).",
        ),
        col(
            "theta_rad",
            Float64,
            false,
            "Drag direction, radians in [0, 2pi), counter-clockwise from the table's +x axis.",
        ),
        col(
            "length_m",
            Float64,
            false,
            "Drag length on the table, metres in [0.01, 0.15].",
        ),
        col(
            "pick_class",
            UInt16,
            false,
            "Pick label: cell of the 20x20 grid over the image, row * 20 + col, [0, 400).",
        ),
        col(
            "theta_bin",
            UInt8,
            false,
            "Direction label: uniform bin of [0, 2pi), [0, 36).",
        ),
        col(
            "length_bin",
            UInt8,
            false,
            "Length label: uniform bin of [0.01, 0.15] m, [0, 10).",
        ),
        col(
            "started_at_ns",
            Int64,
            false,
            "Robot time the action started, ns since the Unix epoch.",
        ),
        col(
            "settled_at_ns",
            Int64,
            false,
            "Robot time the rope settled after the action, ns since the Unix epoch.",
        ),
        col(
            "source_file_hash",
            Utf8,
            false,
            "BLAKE3 of the raw MCAP file this row came from, 64 lowercase hex digits.",
        ),
        col(
            "request_log_offset",
            UInt64,
            false,
            "Byte offset in the source file of the MCAP chunk holding the action request.",
        ),
        col(
            "result_log_offset",
            UInt64,
            false,
            "Byte offset in the source file of the MCAP chunk holding the action result.",
        ),
        col(
            "rope_displacement_px",
            Float32,
            false,
            "Mean distance, pixels, from each rope pixel after to the nearest rope pixel before; how far the rope moved.",
        ),
        col(
            "pick_missed_rope",
            Boolean,
            false,
            "Quality flag: the pick point was not on the rope (the gripper lifted nothing).",
        ),
        col(
            "barely_moved",
            Boolean,
            false,
            "Quality flag: the rope moved less than the ingest threshold.",
        ),
        col(
            "rope_left_workspace",
            Boolean,
            false,
            "Quality flag: after the action, fewer rope pixels than the reset threshold are visible.",
        ),
        col(
            "frozen_frame",
            Boolean,
            false,
            "Quality flag: the before and after images are byte-identical, or the frame repeats an earlier one.",
        ),
        col(
            "slipped",
            Boolean,
            false,
            "Quality flag: the rope slipped out of the gripper before the drop point (the robot's ActionResult.slipped), so it did not go where the action asked. False in files of schema version 1, written before the column existed.",
        ),
    ]
}

fn frames_fields() -> Vec<Field> {
    use DataType::*;
    vec![
        col(
            "frame_id",
            Utf8,
            false,
            "Stable id: '<first 16 hex of source_file_hash>-f<camera sequence number>'.",
        ),
        col(
            "episode_id",
            Utf8,
            false,
            "The episode this frame belongs to (episodes.episode_id).",
        ),
        round_col(),
        col(
            "captured_at_ns",
            Int64,
            false,
            "Robot time the frame was captured, ns since the Unix epoch.",
        ),
        col("width", UInt32, false, "Image width, pixels."),
        col("height", UInt32, false, "Image height, pixels."),
        col(
            "encoding",
            Utf8,
            false,
            "Encoding of `image`: 'png', 'jpeg' (bytes exactly as logged) or 'rgb8' (raw, row-major).",
        ),
        col("image", Binary, false, "The RGB camera image, bytes as logged."),
        col(
            "depth_encoding",
            Utf8,
            true,
            "Encoding of `depth`: '32FC1' (little-endian f32 metres from the camera, row-major) or '16UC1' (u16 millimetres); null when the log has no depth.",
        ),
        col(
            "depth",
            Binary,
            true,
            "The depth image aligned with `image`, if logged.",
        ),
        col(
            "rope_pixel_count",
            UInt32,
            false,
            "Number of pixels the segmentation labels as rope.",
        ),
        col(
            "mask",
            Binary,
            false,
            "Rope mask: width*height bits, row-major, least-significant bit first, 1 = rope.",
        ),
        col(
            "points_px",
            List(Arc::new(Field::new("item", Float32, false))),
            false,
            "Point set for registration: x0, y0, x1, y1, ... pixels in the camera image, evenly spread over the mask.",
        ),
        col(
            "thumbnail",
            FixedSizeBinary(THUMBNAIL_BYTES as i32),
            false,
            "32x32 RGB thumbnail (u8, row-major, area-averaged) for the nearest-neighbour baseline.",
        ),
        col(
            "source_file_hash",
            Utf8,
            false,
            "BLAKE3 of the raw MCAP file this frame came from.",
        ),
        col(
            "log_offset",
            UInt64,
            false,
            "Byte offset in the source file of the MCAP chunk holding the frame.",
        ),
    ]
}

/// How an action was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Random,
    Active,
    Demo,
}

impl Source {
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Random => "random",
            Source::Active => "active",
            Source::Demo => "demo",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [Source::Random, Source::Active, Source::Demo]
            .into_iter()
            .find(|v| v.as_str() == s)
    }
}

/// Train or validation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Val,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "train" => Some(Split::Train),
            "val" => Some(Split::Val),
            _ => None,
        }
    }

    /// The split of an episode, from a stable hash of its id: the same episode lands in the same
    /// split whatever else is in the store. `val_per_mille` of 1000 episodes go to validation
    /// (the paper's ~2.5K of ~62.5K pairs is 40 per mille).
    pub fn for_episode(episode_id: &str, val_per_mille: u32) -> Self {
        if fnv1a64(episode_id.as_bytes()) % 1000 < u64::from(val_per_mille) {
            Split::Val
        } else {
            Split::Train
        }
    }
}

/// Default share of episodes in validation, per mille. The paper held out about 4 % of its pairs;
/// at demo scale (a hundred-odd episodes) 4 % is a handful of episodes and a noisy measure, so the
/// default holds out 10 %.
pub const DEFAULT_VAL_PER_MILLE: u32 = 100;

/// FNV-1a, 64-bit: tiny, stable across platforms and releases, good enough to spread ids.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_column_is_documented_and_tables_are_versioned() {
        for t in Table::ALL {
            let s = t.schema();
            assert_eq!(s.metadata()[TABLE_KEY], t.name());
            assert_eq!(s.metadata()[VERSION_KEY], t.version().to_string());
            for f in s.fields() {
                let doc = f
                    .metadata()
                    .get(DOC_KEY)
                    .unwrap_or_else(|| panic!("{t}.{} has no doc", f.name()));
                assert!(doc.len() > 10, "{t}.{} doc too short", f.name());
            }
            for p in t.partition_columns() {
                assert!(s.field_with_name(p).is_ok());
                assert!(t.file_schema().field_with_name(p).is_err());
            }
            for b in t.blob_columns() {
                assert!(s.field_with_name(b).is_ok(), "{t} blob column {b} missing");
            }
            assert_eq!(Table::from_name(t.name()), Some(t));
        }
    }

    #[test]
    fn added_columns_are_absent_from_older_file_schemas_only() {
        for t in Table::ALL {
            assert_eq!(t.file_schema_at(t.version()), t.file_schema(), "{t}");
            for c in t.added_columns() {
                assert!((2..=t.version()).contains(&c.since_version), "{t}.{}", c.name);
                let f = t.schema().field_with_name(c.name).unwrap().clone();
                assert_eq!(f.data_type(), &c.default.data_type(), "{t}.{}", c.name);
                assert_eq!(c.default.array(3).len(), 3);
                assert!(t.file_schema_at(c.since_version - 1).field_with_name(c.name).is_err());
                assert!(t.file_schema_at(c.since_version).field_with_name(c.name).is_ok());
            }
        }
        let v1 = Table::Transitions.file_schema_at(1);
        assert_eq!(v1.fields().len() + 1, Table::Transitions.file_schema().fields().len());
        assert_eq!(
            Table::Transitions.added_column("slipped").map(|c| c.default),
            Some(ColumnDefault::Bool(false))
        );
        assert_eq!(Table::Transitions.added_column("frozen_frame"), None);
    }

    #[test]
    fn quality_flags_are_documented_boolean_columns() {
        let s = Table::Transitions.schema();
        for flag in TRANSITION_QUALITY_FLAGS {
            let f = s.field_with_name(flag).unwrap();
            assert_eq!(f.data_type(), &DataType::Boolean, "{flag}");
            assert!(f.metadata()[DOC_KEY].starts_with("Quality flag:"), "{flag}");
        }
    }

    #[test]
    fn split_is_stable_and_near_its_share() {
        assert_eq!(
            Split::for_episode("abc-e00001", 40),
            Split::for_episode("abc-e00001", 40)
        );
        let val = (0..10_000)
            .filter(|i| Split::for_episode(&format!("f00d-e{i:05}"), 40) == Split::Val)
            .count();
        assert!((250..550).contains(&val), "{val} of 10000 in val");
        assert_eq!(Split::for_episode("x", 0), Split::Train);
        assert_eq!(Split::for_episode("x", 1000), Split::Val);
    }

    #[test]
    fn sources_and_splits_parse() {
        for s in [Source::Random, Source::Active, Source::Demo] {
            assert_eq!(Source::parse(s.as_str()), Some(s));
        }
        assert_eq!(Source::parse("bogus"), None);
        assert_eq!(Split::parse("val"), Some(Split::Val));
    }
}
