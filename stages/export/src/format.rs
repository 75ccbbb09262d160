//! The LeRobot v3.0 layout (lerobot's `datasets/utils.py`, `feature_utils.py`, `io_utils.py`):
//! the feature list of `meta/info.json`, the Arrow schema of the data files that matches it,
//! the Hugging Face `datasets` features stored in each data file's `huggingface` metadata (so
//! `datasets` sees the image column as an `Image`), and the small parquet files of `meta/`
//! (`tasks.parquet` with the pandas index metadata lerobot's `load_tasks` expects, and the
//! episodes table).

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{ArrayRef, Int64Array, ListArray, RecordBatch, StringArray};
use arrow::buffer::OffsetBuffer;
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};
use parquet::schema::types::ColumnPath;
use ropeline_schemas::ImageSize;
use ropeline_schemas::tables::TRANSITION_QUALITY_FLAGS;
use serde_json::{Map, Value, json};

use crate::error::{ExportError, Result, io};

/// The version lerobot checks before reading a dataset.
pub const CODEBASE_VERSION: &str = "v3.0";
/// `data_path` of `meta/info.json`, lerobot's `DEFAULT_DATA_PATH`.
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
/// The episodes metadata file (all episodes fit one file: lerobot's `write_episodes` does the same).
pub const EPISODES_PATH: &str = "meta/episodes/chunk-000/file-000.parquet";
pub const TASKS_PATH: &str = "meta/tasks.parquet";
pub const INFO_PATH: &str = "meta/info.json";
pub const STATS_PATH: &str = "meta/stats.json";
/// Where the export records what it was made from (not a LeRobot file; LeRobot ignores it).
pub const PROVENANCE_PATH: &str = "meta/ropeline.json";
/// One frame per action: LeRobot needs an integer frame rate, and an action takes ~27.5 s of
/// robot time, so `timestamp` counts actions (frame `i` of an episode is at `i` s).
pub const FPS: u32 = 1;

pub const IMAGE: &str = "observation.image";
pub const ACTION: &str = "action";
/// The names of the `action` vector's components, in order.
pub const ACTION_NAMES: [&str; 4] = ["pick_x_px", "pick_y_px", "theta_rad", "length_m"];
/// The discretised action classes (the model's labels), in order.
pub const CLASS_FEATURES: [&str; 3] = ["action.pick_class", "action.theta_bin", "action.length_bin"];
pub const TRANSITION_ID: &str = "transition_id";

/// The path of data file `(chunk, file)`, `DATA_PATH` filled in.
pub fn data_file_path(chunk: u64, file: u64) -> String {
    format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
}

/// The quality flag features: `quality.<flag>`, in the order of `TRANSITION_QUALITY_FLAGS`.
pub fn flag_features() -> Vec<String> {
    TRANSITION_QUALITY_FLAGS
        .iter()
        .map(|f| format!("quality.{f}"))
        .collect()
}

/// One column of the data files as `meta/info.json` describes it.
#[derive(Debug, Clone)]
pub(crate) struct Feature {
    pub(crate) name: String,
    pub(crate) dtype: &'static str,
    pub(crate) shape: Vec<u32>,
    pub(crate) names: Option<Vec<String>>,
}

impl Feature {
    fn scalar(name: &str, dtype: &'static str) -> Self {
        Self {
            name: name.to_owned(),
            dtype,
            shape: vec![1],
            names: None,
        }
    }

    fn info_json(&self) -> Value {
        let mut m = Map::new();
        m.insert("dtype".into(), json!(self.dtype));
        m.insert("shape".into(), json!(self.shape));
        m.insert("names".into(), json!(self.names));
        if self.dtype == "image" {
            m.insert("info".into(), json!({"is_depth_map": false}));
        }
        Value::Object(m)
    }

    /// The `datasets` feature (datasets >= 4: `List` with a length for fixed-size vectors).
    fn hf_json(&self) -> Value {
        let value = json!({"dtype": self.dtype, "_type": "Value"});
        match (self.dtype, self.shape.as_slice()) {
            ("image", _) => json!({"_type": "Image"}),
            (_, [1]) => value,
            (_, [n]) => json!({"feature": value, "length": n, "_type": "List"}),
            _ => value,
        }
    }

    fn arrow_type(&self) -> DataType {
        let scalar = match self.dtype {
            "float32" => DataType::Float32,
            "int64" => DataType::Int64,
            "bool" => DataType::Boolean,
            _ => DataType::Utf8,
        };
        match (self.dtype, self.shape.as_slice()) {
            ("image", _) => image_type(),
            (_, [n]) if *n > 1 => DataType::FixedSizeList(Arc::new(Field::new("item", scalar, true)), *n as i32),
            _ => scalar,
        }
    }
}

/// `struct<bytes: binary, path: string>`, the Arrow type of `datasets.Image()`.
pub(crate) fn image_type() -> DataType {
    DataType::Struct(image_fields().into())
}

pub(crate) fn image_fields() -> Vec<Field> {
    vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ]
}

/// Every column of the data files, in file order: the before image, the action and its classes,
/// the quality flags, the transition's id in the store, and LeRobot's five default features.
pub(crate) fn features(size: ImageSize) -> Vec<Feature> {
    let mut f = vec![
        Feature {
            name: IMAGE.to_owned(),
            dtype: "image",
            shape: vec![size.height, size.width, 3],
            names: Some(vec!["height".into(), "width".into(), "channels".into()]),
        },
        Feature {
            name: ACTION.to_owned(),
            dtype: "float32",
            shape: vec![ACTION_NAMES.len() as u32],
            names: Some(ACTION_NAMES.iter().map(|s| s.to_string()).collect()),
        },
    ];
    f.extend(CLASS_FEATURES.iter().map(|n| Feature::scalar(n, "int64")));
    f.extend(flag_features().iter().map(|n| Feature::scalar(n, "bool")));
    f.push(Feature::scalar(TRANSITION_ID, "string"));
    f.push(Feature::scalar("timestamp", "float32"));
    for n in ["frame_index", "episode_index", "index", "task_index"] {
        f.push(Feature::scalar(n, "int64"));
    }
    f
}

/// The Arrow schema of the data files, with the `huggingface` metadata `datasets` reads (pyarrow
/// takes a file's schema metadata from the stored Arrow schema; the writer also puts it in the
/// Parquet key-value metadata, for readers without Arrow).
pub(crate) fn data_schema(features: &[Feature]) -> SchemaRef {
    Arc::new(Schema::new_with_metadata(
        features
            .iter()
            .map(|f| Field::new(&f.name, f.arrow_type(), true))
            .collect::<Vec<_>>(),
        HashMap::from([(HF_KEY.to_owned(), hf_metadata(features))]),
    ))
}

/// The schema metadata key of `datasets`' features.
pub(crate) const HF_KEY: &str = "huggingface";

pub(crate) fn features_json(features: &[Feature]) -> Value {
    Value::Object(features.iter().map(|f| (f.name.clone(), f.info_json())).collect())
}

/// The `huggingface` metadata of a data file: `{"info": {"features": {...}}}`.
pub(crate) fn hf_metadata(features: &[Feature]) -> String {
    let fs: Map<String, Value> = features.iter().map(|f| (f.name.clone(), f.hf_json())).collect();
    json!({"info": {"features": fs}}).to_string()
}

/// Writer settings of every export file: snappy (lerobot's), a fixed `created_by` so equal
/// exports are equal bytes, no dictionary or statistics for image bytes.
pub(crate) fn writer_properties(metadata: Vec<KeyValue>) -> WriterProperties {
    let metadata = if metadata.is_empty() { None } else { Some(metadata) };
    let image_bytes = ColumnPath::new(vec![IMAGE.to_owned(), "bytes".to_owned()]);
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .set_created_by("ropeline-export".to_owned())
        .set_column_dictionary_enabled(image_bytes.clone(), false)
        .set_column_statistics_enabled(image_bytes, EnabledStatistics::None)
        .set_key_value_metadata(metadata)
        .build()
}

/// A schema's metadata as Parquet key-value pairs, in key order.
pub(crate) fn key_values(schema: &Schema) -> Vec<KeyValue> {
    let mut kv: Vec<KeyValue> = schema
        .metadata()
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    kv.sort_by(|a, b| a.key.cmp(&b.key));
    kv
}

pub(crate) fn arrow_err(what: &str) -> impl FnOnce(arrow::error::ArrowError) -> ExportError + '_ {
    move |source| ExportError::Arrow {
        what: what.to_owned(),
        source,
    }
}

pub(crate) fn parquet_err(path: &Path) -> impl FnOnce(parquet::errors::ParquetError) -> ExportError + '_ {
    move |source| ExportError::Parquet {
        path: path.to_owned(),
        source,
    }
}

/// Writes one batch as a whole Parquet file, its schema metadata in the key-value metadata too.
fn write_small(path: &Path, batch: &RecordBatch) -> Result<()> {
    let metadata = key_values(&batch.schema());
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let file = File::create(path).map_err(io(path))?;
    let props = writer_properties(metadata);
    let mut w = ArrowWriter::try_new(file, batch.schema(), Some(props)).map_err(parquet_err(path))?;
    w.write(batch).map_err(parquet_err(path))?;
    w.close().map_err(parquet_err(path))?;
    Ok(())
}

/// `meta/tasks.parquet`: a `task_index` column and the task strings as the pandas index `task`
/// (what `pandas.DataFrame.to_parquet` writes for lerobot's tasks frame).
pub(crate) fn write_tasks(root: &Path, tasks: &[String]) -> Result<()> {
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null},
        ],
        "creator": {"library": "ropeline-export", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0",
    });
    let schema = Arc::new(Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("task", DataType::Utf8, true),
        ],
        HashMap::from([("pandas".to_owned(), pandas.to_string())]),
    ));
    let batch = RecordBatch::try_new(
        schema,
        vec![
            Arc::new(Int64Array::from_iter_values(0..tasks.len() as i64)),
            Arc::new(StringArray::from_iter_values(tasks)),
        ],
    )
    .map_err(arrow_err("meta/tasks.parquet"))?;
    write_small(&root.join(TASKS_PATH), &batch)
}

/// One row of `meta/episodes/`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EpisodeEntry {
    pub(crate) episode_index: i64,
    pub(crate) task: String,
    pub(crate) length: i64,
    pub(crate) chunk: i64,
    pub(crate) file: i64,
    pub(crate) from: i64,
    pub(crate) to: i64,
    pub(crate) episode_id: String,
    pub(crate) round: i64,
    pub(crate) split: String,
}

/// `meta/episodes/chunk-000/file-000.parquet`: lerobot's episode columns (`episode_index`,
/// `tasks`, `length`, `data/chunk_index`, `data/file_index`, `dataset_from_index`,
/// `dataset_to_index`, `meta/episodes/chunk_index`, `meta/episodes/file_index`) and, under
/// `ropeline/`, the store's episode id, round and split.
pub(crate) fn write_episodes(root: &Path, rows: &[EpisodeEntry]) -> Result<()> {
    let int = |f: fn(&EpisodeEntry) -> i64| Arc::new(Int64Array::from_iter_values(rows.iter().map(f))) as ArrayRef;
    let text = |f: fn(&EpisodeEntry) -> &str| Arc::new(StringArray::from_iter_values(rows.iter().map(f))) as ArrayRef;
    let item = Arc::new(Field::new("item", DataType::Utf8, true));
    let tasks = ListArray::try_new(
        item.clone(),
        OffsetBuffer::from_lengths(rows.iter().map(|_| 1)),
        Arc::new(StringArray::from_iter_values(rows.iter().map(|r| r.task.as_str()))),
        None,
    )
    .map_err(arrow_err(EPISODES_PATH))?;
    let columns: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", int(|r| r.episode_index)),
        ("tasks", Arc::new(tasks)),
        ("length", int(|r| r.length)),
        ("data/chunk_index", int(|r| r.chunk)),
        ("data/file_index", int(|r| r.file)),
        ("dataset_from_index", int(|r| r.from)),
        ("dataset_to_index", int(|r| r.to)),
        ("meta/episodes/chunk_index", int(|_| 0)),
        ("meta/episodes/file_index", int(|_| 0)),
        ("ropeline/episode_id", text(|r| r.episode_id.as_str())),
        ("ropeline/round", int(|r| r.round)),
        ("ropeline/split", text(|r| r.split.as_str())),
    ];
    let schema = Arc::new(Schema::new(
        columns
            .iter()
            .map(|(n, a)| Field::new(*n, a.data_type().clone(), true))
            .collect::<Vec<_>>(),
    ));
    let batch = RecordBatch::try_new(schema, columns.into_iter().map(|(_, a)| a).collect())
        .map_err(arrow_err(EPISODES_PATH))?;
    write_small(&root.join(EPISODES_PATH), &batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_follow_lerobot_conventions() {
        let f = features(ImageSize::new(64, 48));
        let info = features_json(&f);
        assert_eq!(
            info[IMAGE],
            json!({"dtype": "image", "shape": [48, 64, 3], "names": ["height", "width", "channels"], "info": {"is_depth_map": false}})
        );
        assert_eq!(info["action"]["names"], json!(ACTION_NAMES));
        assert_eq!(
            info["timestamp"],
            json!({"dtype": "float32", "shape": [1], "names": null})
        );
        assert_eq!(info["quality.slipped"]["dtype"], json!("bool"));
        let names: Vec<&str> = f.iter().map(|x| x.name.as_str()).collect();
        assert_eq!(
            &names[names.len() - 5..],
            ["timestamp", "frame_index", "episode_index", "index", "task_index"]
        );
        let hf: Value = serde_json::from_str(&hf_metadata(&f)).unwrap();
        assert_eq!(hf["info"]["features"][IMAGE], json!({"_type": "Image"}));
        assert_eq!(hf["info"]["features"]["action"]["length"], json!(4));
        let schema = data_schema(&f);
        assert_eq!(schema.field_with_name(IMAGE).unwrap().data_type(), &image_type());
        assert_eq!(data_file_path(1, 12), "data/chunk-001/file-012.parquet");
    }
}
