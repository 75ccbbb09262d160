//! Typed rows of the store's tables and their conversion to and from Arrow record batches, so
//! that stages never assemble columns by hand. Each row type mirrors its table's schema in
//! [`tables`](crate::tables); the conversions are tested to agree with it column for column.

use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, BinaryArray, BooleanArray, FixedSizeBinaryArray, Float32Array, Float64Array, Int64Array,
    ListArray, RecordBatch, StringArray, UInt8Array, UInt16Array, UInt32Array, UInt64Array,
};
use arrow::buffer::OffsetBuffer;
use arrow::datatypes::{DataType, Field};
use arrow::error::ArrowError;

use crate::tables::{THUMBNAIL_BYTES, Table};

#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    pub episode_id: String,
    pub round: u32,
    pub source: String,
    pub split: String,
    pub source_file_hash: String,
    pub source_file_name: String,
    pub episode_index: u32,
    pub started_at_ns: i64,
    pub ended_at_ns: i64,
    pub transition_count: u32,
    pub frames_not_copied: u64,
    pub ended_by: String,
    pub robot: String,
    pub rope_preset: Option<String>,
    pub table_preset: Option<String>,
    pub seed: Option<u64>,
    pub calibration_json: String,
    pub flagged_transitions: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TransitionRow {
    pub transition_id: String,
    pub episode_id: String,
    pub round: u32,
    pub step: u32,
    pub action_id: u64,
    pub source: String,
    pub split: String,
    pub before_frame_id: String,
    pub after_frame_id: String,
    pub image_width: u32,
    pub image_height: u32,
    pub pick_px_x: f32,
    pub pick_px_y: f32,
    pub drop_px_x: f32,
    pub drop_px_y: f32,
    pub pick_m_x: f64,
    pub pick_m_y: f64,
    pub theta_rad: f64,
    pub length_m: f64,
    pub pick_class: u16,
    pub theta_bin: u8,
    pub length_bin: u8,
    pub started_at_ns: i64,
    pub settled_at_ns: i64,
    pub source_file_hash: String,
    pub request_log_offset: u64,
    pub result_log_offset: u64,
    pub rope_displacement_px: f32,
    pub pick_missed_rope: bool,
    pub barely_moved: bool,
    pub rope_left_workspace: bool,
    pub frozen_frame: bool,
    /// The rope slipped out of the gripper (the robot's `ActionResult.slipped`); a quality flag.
    pub slipped: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FrameRow {
    pub frame_id: String,
    pub episode_id: String,
    pub round: u32,
    pub captured_at_ns: i64,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub image: Vec<u8>,
    pub depth_encoding: Option<String>,
    pub depth: Option<Vec<u8>>,
    pub rope_pixel_count: u32,
    pub mask: Vec<u8>,
    pub points_px: Vec<f32>,
    pub thumbnail: Vec<u8>,
    pub source_file_hash: String,
    pub log_offset: u64,
}

fn strings<'a>(v: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(StringArray::from_iter_values(v))
}

fn opt_strings<'a>(v: impl Iterator<Item = Option<&'a str>>) -> ArrayRef {
    Arc::new(StringArray::from_iter(v))
}

macro_rules! prim {
    ($rows:expr, $arr:ident, $f:ident) => {
        Arc::new($arr::from_iter_values($rows.iter().map(|r| r.$f))) as ArrayRef
    };
}

impl EpisodeRow {
    pub fn to_batch(rows: &[Self]) -> Result<RecordBatch, ArrowError> {
        let cols: Vec<ArrayRef> = vec![
            strings(rows.iter().map(|r| r.episode_id.as_str())),
            prim!(rows, UInt32Array, round),
            strings(rows.iter().map(|r| r.source.as_str())),
            strings(rows.iter().map(|r| r.split.as_str())),
            strings(rows.iter().map(|r| r.source_file_hash.as_str())),
            strings(rows.iter().map(|r| r.source_file_name.as_str())),
            prim!(rows, UInt32Array, episode_index),
            prim!(rows, Int64Array, started_at_ns),
            prim!(rows, Int64Array, ended_at_ns),
            prim!(rows, UInt32Array, transition_count),
            prim!(rows, UInt64Array, frames_not_copied),
            strings(rows.iter().map(|r| r.ended_by.as_str())),
            strings(rows.iter().map(|r| r.robot.as_str())),
            opt_strings(rows.iter().map(|r| r.rope_preset.as_deref())),
            opt_strings(rows.iter().map(|r| r.table_preset.as_deref())),
            Arc::new(UInt64Array::from_iter(rows.iter().map(|r| r.seed))),
            strings(rows.iter().map(|r| r.calibration_json.as_str())),
            prim!(rows, UInt32Array, flagged_transitions),
        ];
        RecordBatch::try_new(Table::Episodes.schema(), cols)
    }

    pub fn from_batch(b: &RecordBatch) -> Result<Vec<Self>, ArrowError> {
        let c = Columns(b);
        let (id, round, source, split) = (c.str("episode_id")?, c.u32("round")?, c.str("source")?, c.str("split")?);
        let (hash, name, idx) = (
            c.str("source_file_hash")?,
            c.str("source_file_name")?,
            c.u32("episode_index")?,
        );
        let (start, end, count) = (
            c.i64("started_at_ns")?,
            c.i64("ended_at_ns")?,
            c.u32("transition_count")?,
        );
        let (not_copied, ended_by, robot) = (c.u64("frames_not_copied")?, c.str("ended_by")?, c.str("robot")?);
        let (rope, table, seed) = (c.str("rope_preset")?, c.str("table_preset")?, c.u64("seed")?);
        let (cal, flagged) = (c.str("calibration_json")?, c.u32("flagged_transitions")?);
        let opt = |a: &StringArray, i: usize| a.is_valid(i).then(|| a.value(i).to_string());
        Ok((0..b.num_rows())
            .map(|i| EpisodeRow {
                episode_id: id.value(i).into(),
                round: round.value(i),
                source: source.value(i).into(),
                split: split.value(i).into(),
                source_file_hash: hash.value(i).into(),
                source_file_name: name.value(i).into(),
                episode_index: idx.value(i),
                started_at_ns: start.value(i),
                ended_at_ns: end.value(i),
                transition_count: count.value(i),
                frames_not_copied: not_copied.value(i),
                ended_by: ended_by.value(i).into(),
                robot: robot.value(i).into(),
                rope_preset: opt(rope, i),
                table_preset: opt(table, i),
                seed: seed.is_valid(i).then(|| seed.value(i)),
                calibration_json: cal.value(i).into(),
                flagged_transitions: flagged.value(i),
            })
            .collect())
    }
}

impl TransitionRow {
    pub fn to_batch(rows: &[Self]) -> Result<RecordBatch, ArrowError> {
        let cols: Vec<ArrayRef> = vec![
            strings(rows.iter().map(|r| r.transition_id.as_str())),
            strings(rows.iter().map(|r| r.episode_id.as_str())),
            prim!(rows, UInt32Array, round),
            prim!(rows, UInt32Array, step),
            prim!(rows, UInt64Array, action_id),
            strings(rows.iter().map(|r| r.source.as_str())),
            strings(rows.iter().map(|r| r.split.as_str())),
            strings(rows.iter().map(|r| r.before_frame_id.as_str())),
            strings(rows.iter().map(|r| r.after_frame_id.as_str())),
            prim!(rows, UInt32Array, image_width),
            prim!(rows, UInt32Array, image_height),
            prim!(rows, Float32Array, pick_px_x),
            prim!(rows, Float32Array, pick_px_y),
            prim!(rows, Float32Array, drop_px_x),
            prim!(rows, Float32Array, drop_px_y),
            prim!(rows, Float64Array, pick_m_x),
            prim!(rows, Float64Array, pick_m_y),
            prim!(rows, Float64Array, theta_rad),
            prim!(rows, Float64Array, length_m),
            prim!(rows, UInt16Array, pick_class),
            prim!(rows, UInt8Array, theta_bin),
            prim!(rows, UInt8Array, length_bin),
            prim!(rows, Int64Array, started_at_ns),
            prim!(rows, Int64Array, settled_at_ns),
            strings(rows.iter().map(|r| r.source_file_hash.as_str())),
            prim!(rows, UInt64Array, request_log_offset),
            prim!(rows, UInt64Array, result_log_offset),
            prim!(rows, Float32Array, rope_displacement_px),
            bools(rows.iter().map(|r| r.pick_missed_rope)),
            bools(rows.iter().map(|r| r.barely_moved)),
            bools(rows.iter().map(|r| r.rope_left_workspace)),
            bools(rows.iter().map(|r| r.frozen_frame)),
            bools(rows.iter().map(|r| r.slipped)),
        ];
        RecordBatch::try_new(Table::Transitions.schema(), cols)
    }

    pub fn from_batch(b: &RecordBatch) -> Result<Vec<Self>, ArrowError> {
        let c = Columns(b);
        let s = |n| c.str(n);
        let (tid, eid, src, split, before, after, hash) = (
            s("transition_id")?,
            s("episode_id")?,
            s("source")?,
            s("split")?,
            s("before_frame_id")?,
            s("after_frame_id")?,
            s("source_file_hash")?,
        );
        let (round, step, w, h) = (
            c.u32("round")?,
            c.u32("step")?,
            c.u32("image_width")?,
            c.u32("image_height")?,
        );
        let (px, py, dx, dy) = (
            c.f32("pick_px_x")?,
            c.f32("pick_px_y")?,
            c.f32("drop_px_x")?,
            c.f32("drop_px_y")?,
        );
        let (mx, my, th, len) = (
            c.f64("pick_m_x")?,
            c.f64("pick_m_y")?,
            c.f64("theta_rad")?,
            c.f64("length_m")?,
        );
        let pc = c.get::<UInt16Array>("pick_class")?;
        let (tb, lb) = (c.get::<UInt8Array>("theta_bin")?, c.get::<UInt8Array>("length_bin")?);
        let (t0, t1, aid) = (c.i64("started_at_ns")?, c.i64("settled_at_ns")?, c.u64("action_id")?);
        let (req, res, disp) = (
            c.u64("request_log_offset")?,
            c.u64("result_log_offset")?,
            c.f32("rope_displacement_px")?,
        );
        let (f1, f2, f3, f4) = (
            c.bool("pick_missed_rope")?,
            c.bool("barely_moved")?,
            c.bool("rope_left_workspace")?,
            c.bool("frozen_frame")?,
        );
        let slipped = c.added_bool(Table::Transitions, "slipped")?;
        Ok((0..b.num_rows())
            .map(|i| TransitionRow {
                transition_id: tid.value(i).into(),
                episode_id: eid.value(i).into(),
                round: round.value(i),
                step: step.value(i),
                action_id: aid.value(i),
                source: src.value(i).into(),
                split: split.value(i).into(),
                before_frame_id: before.value(i).into(),
                after_frame_id: after.value(i).into(),
                image_width: w.value(i),
                image_height: h.value(i),
                pick_px_x: px.value(i),
                pick_px_y: py.value(i),
                drop_px_x: dx.value(i),
                drop_px_y: dy.value(i),
                pick_m_x: mx.value(i),
                pick_m_y: my.value(i),
                theta_rad: th.value(i),
                length_m: len.value(i),
                pick_class: pc.value(i),
                theta_bin: tb.value(i),
                length_bin: lb.value(i),
                started_at_ns: t0.value(i),
                settled_at_ns: t1.value(i),
                source_file_hash: hash.value(i).into(),
                request_log_offset: req.value(i),
                result_log_offset: res.value(i),
                rope_displacement_px: disp.value(i),
                pick_missed_rope: f1.value(i),
                barely_moved: f2.value(i),
                rope_left_workspace: f3.value(i),
                frozen_frame: f4.value(i),
                slipped: slipped.is_some_and(|a| a.value(i)),
            })
            .collect())
    }
}

impl FrameRow {
    pub fn to_batch(rows: &[Self]) -> Result<RecordBatch, ArrowError> {
        for r in rows {
            if r.thumbnail.len() != THUMBNAIL_BYTES {
                return Err(ArrowError::InvalidArgumentError(format!(
                    "frame {}: thumbnail has {} bytes, expected {THUMBNAIL_BYTES}",
                    r.frame_id,
                    r.thumbnail.len()
                )));
            }
        }
        let thumbs = FixedSizeBinaryArray::try_from_iter(rows.iter().map(|r| r.thumbnail.as_slice())).or_else(|e| {
            if rows.is_empty() {
                Ok(FixedSizeBinaryArray::new_null(THUMBNAIL_BYTES as i32, 0))
            } else {
                Err(e)
            }
        })?;
        let points = points_array(rows)?;
        let cols: Vec<ArrayRef> = vec![
            strings(rows.iter().map(|r| r.frame_id.as_str())),
            strings(rows.iter().map(|r| r.episode_id.as_str())),
            prim!(rows, UInt32Array, round),
            prim!(rows, Int64Array, captured_at_ns),
            prim!(rows, UInt32Array, width),
            prim!(rows, UInt32Array, height),
            strings(rows.iter().map(|r| r.encoding.as_str())),
            Arc::new(BinaryArray::from_iter_values(rows.iter().map(|r| r.image.as_slice()))),
            opt_strings(rows.iter().map(|r| r.depth_encoding.as_deref())),
            Arc::new(BinaryArray::from_iter(rows.iter().map(|r| r.depth.as_deref()))),
            prim!(rows, UInt32Array, rope_pixel_count),
            Arc::new(BinaryArray::from_iter_values(rows.iter().map(|r| r.mask.as_slice()))),
            points,
            Arc::new(thumbs),
            strings(rows.iter().map(|r| r.source_file_hash.as_str())),
            prim!(rows, UInt64Array, log_offset),
        ];
        RecordBatch::try_new(Table::Frames.schema(), cols)
    }

    pub fn from_batch(b: &RecordBatch) -> Result<Vec<Self>, ArrowError> {
        let c = Columns(b);
        let (fid, eid, enc, denc, hash) = (
            c.str("frame_id")?,
            c.str("episode_id")?,
            c.str("encoding")?,
            c.str("depth_encoding")?,
            c.str("source_file_hash")?,
        );
        let (round, t, w, h) = (
            c.u32("round")?,
            c.i64("captured_at_ns")?,
            c.u32("width")?,
            c.u32("height")?,
        );
        let (img, depth, mask) = (
            c.get::<BinaryArray>("image")?,
            c.get::<BinaryArray>("depth")?,
            c.get::<BinaryArray>("mask")?,
        );
        let (count, off) = (c.u32("rope_pixel_count")?, c.u64("log_offset")?);
        let points = c.get::<ListArray>("points_px")?;
        let thumbs = c.get::<FixedSizeBinaryArray>("thumbnail")?;
        let mut out = Vec::with_capacity(b.num_rows());
        for i in 0..b.num_rows() {
            let pts = points.value(i);
            let pts = pts
                .as_any()
                .downcast_ref::<Float32Array>()
                .ok_or_else(|| ArrowError::SchemaError("points_px items are not f32".into()))?;
            out.push(FrameRow {
                frame_id: fid.value(i).into(),
                episode_id: eid.value(i).into(),
                round: round.value(i),
                captured_at_ns: t.value(i),
                width: w.value(i),
                height: h.value(i),
                encoding: enc.value(i).into(),
                image: img.value(i).to_vec(),
                depth_encoding: denc.is_valid(i).then(|| denc.value(i).to_string()),
                depth: depth.is_valid(i).then(|| depth.value(i).to_vec()),
                rope_pixel_count: count.value(i),
                mask: mask.value(i).to_vec(),
                points_px: pts.values().to_vec(),
                thumbnail: thumbs.value(i).to_vec(),
                source_file_hash: hash.value(i).into(),
                log_offset: off.value(i),
            });
        }
        Ok(out)
    }
}

fn bools(v: impl Iterator<Item = bool>) -> ArrayRef {
    Arc::new(BooleanArray::from(v.collect::<Vec<_>>()))
}

fn points_array(rows: &[FrameRow]) -> Result<ArrayRef, ArrowError> {
    let values = Float32Array::from_iter_values(rows.iter().flat_map(|r| r.points_px.iter().copied()));
    let offsets = OffsetBuffer::from_lengths(rows.iter().map(|r| r.points_px.len()));
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    Ok(Arc::new(ListArray::try_new(item, offsets, Arc::new(values), None)?))
}

/// Why a batch has no usable column of a name.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ColumnError {
    #[error("column {0} is missing")]
    Missing(String),
    #[error("column {column} is {found}, not the expected type")]
    WrongType { column: String, found: DataType },
}

/// A batch's column `name` as the array type `T` (e.g. `StringArray`, `UInt32Array`), or an
/// error naming the column. Every stage reading the store's tables reads columns through this.
pub fn column<'a, T: Array + 'static>(batch: &'a RecordBatch, name: &str) -> Result<&'a T, ColumnError> {
    let c = batch
        .column_by_name(name)
        .ok_or_else(|| ColumnError::Missing(name.to_owned()))?;
    c.as_any().downcast_ref::<T>().ok_or_else(|| ColumnError::WrongType {
        column: name.to_owned(),
        found: c.data_type().clone(),
    })
}

/// Typed access to a batch's columns by name, with errors that name the column.
struct Columns<'a>(&'a RecordBatch);

impl Columns<'_> {
    fn get<T: Array + 'static>(&self, name: &str) -> Result<&T, ArrowError> {
        column(self.0, name).map_err(|e| ArrowError::SchemaError(e.to_string()))
    }
    fn str(&self, n: &str) -> Result<&StringArray, ArrowError> {
        self.get(n)
    }
    fn u32(&self, n: &str) -> Result<&UInt32Array, ArrowError> {
        self.get(n)
    }
    fn u64(&self, n: &str) -> Result<&UInt64Array, ArrowError> {
        self.get(n)
    }
    fn i64(&self, n: &str) -> Result<&Int64Array, ArrowError> {
        self.get(n)
    }
    fn f32(&self, n: &str) -> Result<&Float32Array, ArrowError> {
        self.get(n)
    }
    fn f64(&self, n: &str) -> Result<&Float64Array, ArrowError> {
        self.get(n)
    }
    fn bool(&self, n: &str) -> Result<&BooleanArray, ArrowError> {
        self.get(n)
    }
    /// A boolean column added after `table`'s first schema version: `None` (read as its default,
    /// `false`) when a batch from an older file lacks it, an error if it has the wrong type.
    fn added_bool(&self, table: Table, n: &str) -> Result<Option<&BooleanArray>, ArrowError> {
        debug_assert!(table.added_column(n).is_some(), "{n} is not an added column of {table}");
        match self.0.column_by_name(n) {
            None => Ok(None),
            Some(_) => self.bool(n).map(Some),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn a_missing_or_mistyped_column_is_named() {
        let batch =
            RecordBatch::try_from_iter([("round", Arc::new(UInt32Array::from(vec![1u32])) as ArrayRef)]).unwrap();
        assert_eq!(column::<UInt32Array>(&batch, "round").unwrap().value(0), 1);
        assert_eq!(
            column::<UInt32Array>(&batch, "split").unwrap_err(),
            ColumnError::Missing("split".into())
        );
        let e = column::<StringArray>(&batch, "round").unwrap_err();
        assert_eq!(e.to_string(), "column round is UInt32, not the expected type");
    }

    pub fn episode(i: u32) -> EpisodeRow {
        EpisodeRow {
            episode_id: format!("abcd-e{i:05}"),
            round: 0,
            source: "random".into(),
            split: "train".into(),
            source_file_hash: "ab".repeat(32),
            source_file_name: "log.mcap".into(),
            episode_index: i,
            started_at_ns: 1,
            ended_at_ns: 2,
            transition_count: 3,
            frames_not_copied: 4,
            ended_by: "reset".into(),
            robot: "ropeline-sim".into(),
            rope_preset: Some("red".into()),
            table_preset: None,
            seed: Some(7),
            calibration_json: "{}".into(),
            flagged_transitions: 0,
        }
    }

    pub fn transition(i: u32) -> TransitionRow {
        TransitionRow {
            transition_id: format!("abcd-e00000-t{i:05}"),
            episode_id: "abcd-e00000".into(),
            round: 0,
            step: i,
            action_id: u64::from(i) + 10,
            source: "random".into(),
            split: "train".into(),
            before_frame_id: format!("abcd-f{}", 2 * i),
            after_frame_id: format!("abcd-f{}", 2 * i + 1),
            image_width: 240,
            image_height: 240,
            pick_px_x: 10.5,
            pick_px_y: 20.5,
            drop_px_x: 30.0,
            drop_px_y: -4.0,
            pick_m_x: 0.1,
            pick_m_y: -0.2,
            theta_rad: 1.0,
            length_m: 0.05,
            pick_class: 42,
            theta_bin: 5,
            length_bin: 2,
            started_at_ns: 1,
            settled_at_ns: 2,
            source_file_hash: "ab".repeat(32),
            request_log_offset: 3,
            result_log_offset: 4,
            rope_displacement_px: 2.5,
            pick_missed_rope: i == 1,
            barely_moved: false,
            rope_left_workspace: false,
            frozen_frame: false,
            slipped: i == 2,
        }
    }

    #[test]
    fn transitions_round_trip_and_a_batch_without_slipped_reads_as_not_slipped() {
        let ts: Vec<_> = (0..3).map(transition).collect();
        let b = TransitionRow::to_batch(&ts).unwrap();
        assert_eq!(b.schema(), Table::Transitions.schema());
        assert_eq!(TransitionRow::from_batch(&b).unwrap(), ts);

        // A batch as a schema-version-1 file holds it: no `slipped` column.
        let mut old = b.clone();
        old.remove_column(b.schema().index_of("slipped").unwrap());
        let read = TransitionRow::from_batch(&old).unwrap();
        assert!(read.iter().all(|t| !t.slipped));
        assert_eq!(read[1], ts[1]);

        // A `slipped` column of the wrong type is an error, not a silent false.
        let mut fields: Vec<_> = old.schema().fields().iter().cloned().collect();
        fields.push(Arc::new(Field::new("slipped", DataType::UInt8, false)));
        let mut columns = old.columns().to_vec();
        columns.push(Arc::new(UInt8Array::from(vec![1u8, 0, 1])));
        let bad = RecordBatch::try_new(Arc::new(arrow::datatypes::Schema::new(fields)), columns).unwrap();
        let e = TransitionRow::from_batch(&bad).unwrap_err();
        assert!(e.to_string().contains("slipped"), "{e}");
    }

    fn frame(i: u32) -> FrameRow {
        FrameRow {
            frame_id: format!("abcd-f{i}"),
            episode_id: "abcd-e00000".into(),
            round: 1,
            captured_at_ns: 5,
            width: 4,
            height: 2,
            encoding: "rgb8".into(),
            image: vec![1; 24],
            depth_encoding: i.is_multiple_of(2).then(|| "32FC1".into()),
            depth: i.is_multiple_of(2).then(|| vec![0; 32]),
            rope_pixel_count: 3,
            mask: vec![0b101],
            points_px: (0..2 * i).map(|v| v as f32).collect(),
            thumbnail: vec![9; THUMBNAIL_BYTES],
            source_file_hash: "cd".repeat(32),
            log_offset: 99,
        }
    }

    #[test]
    fn rows_round_trip_and_match_the_table_schemas() {
        let eps = vec![episode(0), episode(1)];
        let b = EpisodeRow::to_batch(&eps).unwrap();
        assert_eq!(b.schema(), Table::Episodes.schema());
        assert_eq!(EpisodeRow::from_batch(&b).unwrap(), eps);

        let frames: Vec<_> = (0..3).map(frame).collect();
        let b = FrameRow::to_batch(&frames).unwrap();
        assert_eq!(b.schema(), Table::Frames.schema());
        assert_eq!(FrameRow::from_batch(&b).unwrap(), frames);
        assert!(
            FrameRow::to_batch(&[FrameRow {
                thumbnail: vec![0; 5],
                ..frame(0)
            }])
            .is_err()
        );
        assert_eq!(FrameRow::to_batch(&[]).unwrap().num_rows(), 0);
    }
}
