//! `export_lerobot`: a pinned snapshot as a LeRobot v3.0 dataset folder.
//!
//! The folder is written aside (`.<name>.partial-<pid>` beside `--out`) and renamed into place
//! when whole, so a killed export leaves no half dataset under the name a trainer would read.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Int64Array, RecordBatch, StringArray,
    StructArray,
};
use arrow::datatypes::{DataType, Field, SchemaRef};
use parquet::arrow::ArrowWriter;
use ropeline_store::{Snapshot, SnapshotId};
use serde::Serialize;
use serde_json::{Value, json};

use crate::error::{ExportError, Result, io};
use crate::format::{self, EpisodeEntry, Feature};
use crate::frames::{self, Images};
use crate::plan::{self, PlannedEpisode};
use crate::stats::Running;

/// How the data files are cut.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// A data file is closed before the episode that would take it past this size (LeRobot's
    /// `data_files_size_in_mb`; default 100). An episode is never split across files.
    pub data_file_size_mb: f64,
    /// Data files per `chunk-NNN` folder (LeRobot's `chunks_size`; default 1000).
    pub chunks_size: u32,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            data_file_size_mb: 100.0,
            chunks_size: 1000,
        }
    }
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExportSummary {
    pub out: PathBuf,
    pub snapshot: SnapshotId,
    pub episodes: usize,
    pub frames: u64,
    pub tasks: Vec<String>,
    pub data_files: Vec<String>,
    /// Bytes of the data files.
    pub data_bytes: u64,
    /// Episodes of the snapshot without transitions, not exported.
    pub skipped_empty_episodes: usize,
}

/// Removes the partial folder unless the export finished.
struct Partial {
    path: PathBuf,
    done: bool,
}

impl Drop for Partial {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

fn check_out(out: &Path) -> Result<()> {
    let bad = |reason: &str| ExportError::OutExists {
        path: out.to_owned(),
        reason: reason.to_owned(),
    };
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(bad("it exists and is not empty"));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) if out.exists() && !out.is_dir() => Err(bad(&format!("it exists and is not a folder ({e})"))),
        Err(e) => Err(io(out)(e)),
    }
}

fn partial_path(out: &Path) -> Result<PathBuf> {
    let name = out
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| ExportError::Options(format!("--out {} has no folder name", out.display())))?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_owned(),
        _ => PathBuf::from("."),
    };
    Ok(parent.join(format!(".{name}.partial-{}", std::process::id())))
}

/// Statistics of every non-image, non-string feature, by feature order.
struct FeatureStats(Vec<(String, Running)>);

impl FeatureStats {
    fn new(features: &[Feature]) -> Self {
        Self(
            features
                .iter()
                .filter(|f| f.dtype != "image" && f.dtype != "string")
                .map(|f| (f.name.clone(), Running::new(f.shape.iter().product::<u32>() as usize)))
                .collect(),
        )
    }
}

/// The data columns of one episode and its statistics.
fn episode_batch(
    schema: &SchemaRef,
    images: &Images,
    e: &PlannedEpisode,
    episode_index: i64,
    stats: &mut FeatureStats,
) -> Result<RecordBatch> {
    let n = e.steps.len();
    let mut png = Vec::with_capacity(n);
    for i in 0..n as u64 {
        png.push(images.png(e.from + i)?);
    }
    let image = StructArray::try_new(
        format::image_fields().into(),
        vec![
            Arc::new(BinaryArray::from_iter_values(png.iter())) as ArrayRef,
            Arc::new(StringArray::from(vec![None::<&str>; n])),
        ],
        None,
    )
    .map_err(format::arrow_err("the image column"))?;
    let action_values = Float32Array::from_iter_values(e.steps.iter().flat_map(|s| s.action));
    let item = Arc::new(Field::new("item", DataType::Float32, true));
    let action = FixedSizeListArray::try_new(item, format::ACTION_NAMES.len() as i32, Arc::new(action_values), None)
        .map_err(format::arrow_err("the action column"))?;
    let int = |v: Vec<i64>| Arc::new(Int64Array::from(v)) as ArrayRef;
    let mut columns: Vec<ArrayRef> = vec![Arc::new(image), Arc::new(action)];
    columns.push(int(e.steps.iter().map(|s| s.pick_class).collect()));
    columns.push(int(e.steps.iter().map(|s| s.theta_bin).collect()));
    columns.push(int(e.steps.iter().map(|s| s.length_bin).collect()));
    for f in 0..format::flag_features().len() {
        columns.push(Arc::new(BooleanArray::from(
            e.steps.iter().map(|s| s.flags[f]).collect::<Vec<_>>(),
        )));
    }
    columns.push(Arc::new(StringArray::from_iter_values(
        e.steps.iter().map(|s| s.transition_id.as_str()),
    )));
    let frame_index: Vec<i64> = (0..n as i64).collect();
    columns.push(Arc::new(Float32Array::from_iter_values(
        frame_index.iter().map(|&i| i as f32 / format::FPS as f32),
    )));
    columns.push(int(frame_index.clone()));
    columns.push(int(vec![episode_index; n]));
    columns.push(int((0..n as i64).map(|i| e.from as i64 + i).collect()));
    columns.push(int(vec![e.task_index as i64; n]));
    for (i, s) in e.steps.iter().enumerate() {
        let fi = i as f64;
        let values: Vec<Vec<f64>> = vec![
            s.action.iter().map(|&v| f64::from(v)).collect(),
            vec![s.pick_class as f64],
            vec![s.theta_bin as f64],
            vec![s.length_bin as f64],
        ];
        let flags = s.flags.iter().map(|&b| vec![if b { 1.0 } else { 0.0 }]);
        let defaults = [
            fi / f64::from(format::FPS),
            fi,
            episode_index as f64,
            (e.from as f64) + fi,
            e.task_index as f64,
        ]
        .map(|v| vec![v]);
        for ((_, r), v) in stats.0.iter_mut().zip(values.into_iter().chain(flags).chain(defaults)) {
            r.push(&v);
        }
    }
    RecordBatch::try_new(schema.clone(), columns).map_err(format::arrow_err("a data file's rows"))
}

/// An open data file.
struct DataFile {
    chunk: u64,
    file: u64,
    path: PathBuf,
    writer: ArrowWriter<File>,
}

fn open_data_file(root: &Path, chunk: u64, file: u64, schema: &SchemaRef) -> Result<DataFile> {
    let path = root.join(format::data_file_path(chunk, file));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let f = File::create(&path).map_err(io(&path))?;
    let props = format::writer_properties(format::key_values(schema));
    let writer = ArrowWriter::try_new(f, schema.clone(), Some(props)).map_err(format::parquet_err(&path))?;
    Ok(DataFile {
        chunk,
        file,
        path,
        writer,
    })
}

/// Exports snapshot `snap` as a LeRobot v3.0 dataset into the new folder `out`.
pub fn export_lerobot(snap: &Snapshot<'_>, out: &Path, opts: &ExportOptions) -> Result<ExportSummary> {
    if !(opts.data_file_size_mb.is_finite() && opts.data_file_size_mb > 0.0) {
        return Err(ExportError::Options(format!(
            "the data file size must be a positive number of MB, not {}",
            opts.data_file_size_mb
        )));
    }
    if opts.chunks_size == 0 {
        return Err(ExportError::Options("the chunk size must be at least 1 file".into()));
    }
    check_out(out)?;
    let plan = plan::plan(snap)?;
    if plan.total_frames == 0 {
        return Err(ExportError::Empty(snap.id()));
    }
    let partial = Partial {
        path: partial_path(out)?,
        done: false,
    };
    if partial.path.exists() {
        std::fs::remove_dir_all(&partial.path).map_err(io(&partial.path))?;
    }
    std::fs::create_dir_all(partial.path.join("meta")).map_err(io(&partial.path))?;
    let root = partial.path.clone();
    let images = frames::spill(snap, &plan, &root.join(".frames.spill"))?;

    let features = format::features(images.size);
    let schema = format::data_schema(&features);
    let limit = (opts.data_file_size_mb * 1024.0 * 1024.0) as u64;
    let mut stats = FeatureStats::new(&features);
    let mut entries = Vec::with_capacity(plan.episodes.len());
    let mut data_files = Vec::new();
    let mut data_bytes = 0u64;
    let mut current: Option<DataFile> = None;
    let (mut chunk, mut file) = (0u64, 0u64);
    let close = |d: DataFile, files: &mut Vec<String>, bytes: &mut u64| -> Result<()> {
        d.writer.close().map_err(format::parquet_err(&d.path))?;
        *bytes += std::fs::metadata(&d.path).map_err(io(&d.path))?.len();
        files.push(format::data_file_path(d.chunk, d.file));
        Ok(())
    };
    for (episode_index, e) in plan.episodes.iter().enumerate() {
        let estimate: u64 = (0..e.steps.len() as u64)
            .map(|i| images.slots.get((e.from + i) as usize).map_or(0, |s| s.len) + 128)
            .sum();
        let mut d = match current.take() {
            // lerobot's rule: the next episode goes to a new file when it would reach the limit.
            Some(d) if d.writer.bytes_written() as u64 + estimate >= limit => {
                close(d, &mut data_files, &mut data_bytes)?;
                (chunk, file) = if file + 1 == u64::from(opts.chunks_size) {
                    (chunk + 1, 0)
                } else {
                    (chunk, file + 1)
                };
                open_data_file(&root, chunk, file, &schema)?
            }
            Some(d) => d,
            None => open_data_file(&root, chunk, file, &schema)?,
        };
        let batch = episode_batch(&schema, &images, e, episode_index as i64, &mut stats)?;
        // One row group per episode, as lerobot writes them.
        d.writer.write(&batch).map_err(format::parquet_err(&d.path))?;
        d.writer.flush().map_err(format::parquet_err(&d.path))?;
        entries.push(EpisodeEntry {
            episode_index: episode_index as i64,
            task: plan.tasks.get(e.task_index).cloned().unwrap_or_default(),
            length: e.steps.len() as i64,
            chunk: d.chunk as i64,
            file: d.file as i64,
            from: e.from as i64,
            to: (e.from + e.steps.len() as u64) as i64,
            episode_id: e.episode_id.clone(),
            round: i64::from(e.round),
            split: e.split.clone(),
        });
        current = Some(d);
    }
    if let Some(d) = current.take() {
        close(d, &mut data_files, &mut data_bytes)?;
    }

    format::write_episodes(&root, &entries)?;
    format::write_tasks(&root, &plan.tasks)?;
    let mut stats_json = serde_json::Map::new();
    stats_json.insert(format::IMAGE.to_owned(), images.stats.to_json());
    for (name, r) in &stats.0 {
        stats_json.insert(name.clone(), r.to_json());
    }
    write_json(&root.join(format::STATS_PATH), &Value::Object(stats_json))?;
    let size_mb = if opts.data_file_size_mb.fract() == 0.0 {
        json!(opts.data_file_size_mb as u64)
    } else {
        json!(opts.data_file_size_mb)
    };
    let splits: serde_json::Map<String, Value> = plan
        .splits
        .iter()
        .map(|(name, from, to)| (name.clone(), json!(format!("{from}:{to}"))))
        .collect();
    let info = json!({
        "codebase_version": format::CODEBASE_VERSION,
        "robot_type": plan.robot_type,
        "total_episodes": plan.episodes.len(),
        "total_frames": plan.total_frames,
        "total_tasks": plan.tasks.len(),
        "chunks_size": opts.chunks_size,
        "data_files_size_in_mb": size_mb,
        "video_files_size_in_mb": 200,
        "fps": format::FPS,
        "splits": splits,
        "data_path": format::DATA_PATH,
        "video_path": null,
        "features": format::features_json(&features),
    });
    write_json(&root.join(format::INFO_PATH), &info)?;
    let provenance = json!({
        "exporter": format!("ropeline-export {}", env!("CARGO_PKG_VERSION")),
        "snapshot": snap.id().0,
        "episodes_without_transitions_skipped": plan.empty_episodes,
        "frame": "one row per transition: observation.image is its before image; the after image is the next row's (the last one of an episode is not exported)",
    });
    write_json(&root.join(format::PROVENANCE_PATH), &provenance)?;
    drop(images);

    // Into place: an empty `out` folder is replaced, anything else was refused above.
    if out.exists() {
        std::fs::remove_dir(out).map_err(io(out))?;
    }
    std::fs::rename(&root, out).map_err(io(out))?;
    let mut partial = partial;
    partial.done = true;
    Ok(ExportSummary {
        out: out.to_owned(),
        snapshot: snap.id(),
        episodes: plan.episodes.len(),
        frames: plan.total_frames,
        tasks: plan.tasks,
        data_files,
        data_bytes,
        skipped_empty_episodes: plan.empty_episodes,
    })
}

fn write_json(path: &Path, value: &Value) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value).map_err(|e| ExportError::Options(e.to_string()))?;
    text.push('\n');
    std::fs::write(path, text).map_err(io(path))
}
