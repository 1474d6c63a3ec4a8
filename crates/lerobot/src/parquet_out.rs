//! The Parquet files of an export: one data file per episode, the episodes table and the tasks
//! table, with the column types and schema metadata LeRobot (through Hugging Face `datasets`
//! and pandas) writes and reads.

use std::collections::HashMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    LargeStringArray, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{Value, json};

use crate::{Column, Error, Feature, Result};

fn pq_err(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |message| Error::Parquet {
        path: path.to_path_buf(),
        message,
    }
}

/// The list item field `datasets` writes.
fn element(dt: DataType) -> Arc<Field> {
    Arc::new(Field::new("element", dt, true))
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

/// The arrow array and `datasets` feature JSON of one column.
fn column_array(col: &Column) -> Result<(ArrayRef, DataType, Value), String> {
    Ok(match col {
        // LeRobot reads a feature of shape [1] as a scalar column.
        Column::F32 { width: 1, values } => (
            Arc::new(Float32Array::from(values.clone())),
            DataType::Float32,
            json!({"dtype": "float32", "_type": "Value"}),
        ),
        Column::F32 { width, values } => {
            let inner: ArrayRef = Arc::new(Float32Array::from(values.clone()));
            let field = element(DataType::Float32);
            let arr = FixedSizeListArray::try_new(field.clone(), *width as i32, inner, None)
                .map_err(|e| e.to_string())?;
            (
                Arc::new(arr),
                DataType::FixedSizeList(field, *width as i32),
                json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": width, "_type": "List"}),
            )
        }
        Column::F64(values) => (
            Arc::new(Float64Array::from(values.clone())),
            DataType::Float64,
            json!({"dtype": "float64", "_type": "Value"}),
        ),
        Column::I64 { width: 1, values } => (
            Arc::new(Int64Array::from(values.clone())),
            DataType::Int64,
            json!({"dtype": "int64", "_type": "Value"}),
        ),
        Column::I64 { width, values } => {
            let inner: ArrayRef = Arc::new(Int64Array::from(values.clone()));
            let field = element(DataType::Int64);
            let arr = FixedSizeListArray::try_new(field.clone(), *width as i32, inner, None)
                .map_err(|e| e.to_string())?;
            (
                Arc::new(arr),
                DataType::FixedSizeList(field, *width as i32),
                json!({"feature": {"dtype": "int64", "_type": "Value"}, "length": width, "_type": "List"}),
            )
        }
        Column::Video { .. } => return Err("a video feature is not a data column".into()),
        Column::Image { pngs, .. } => {
            let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(pngs.iter()));
            let paths: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; pngs.len()]));
            let arr = StructArray::try_new(image_fields(), vec![bytes, paths], None)
                .map_err(|e| e.to_string())?;
            (
                Arc::new(arr),
                DataType::Struct(image_fields()),
                json!({"_type": "Image"}),
            )
        }
    })
}

fn props() -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build()
}

fn write_batch(path: &Path, schema: Arc<Schema>, arrays: Vec<ArrayRef>) -> Result<()> {
    let err = pq_err(path);
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(|e| err(e.to_string()))?;
    }
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| err(e.to_string()))?;
    let file = File::create(path).map_err(|e| err(e.to_string()))?;
    let mut w =
        ArrowWriter::try_new(file, schema, Some(props())).map_err(|e| err(e.to_string()))?;
    w.write(&batch).map_err(|e| err(e.to_string()))?;
    w.close().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// One episode's data file: a column per feature, `datasets`' feature description in the
/// schema's `huggingface` metadata.
pub(crate) fn write_data(path: &Path, features: &[Feature], rows: usize) -> Result<()> {
    let err = pq_err(path);
    let mut fields = Vec::new();
    let mut arrays = Vec::new();
    let mut hf = serde_json::Map::new();
    for f in features {
        if matches!(f.column, Column::Video { .. }) {
            continue;
        }
        let (arr, dt, feature) = column_array(&f.column).map_err(&err)?;
        if arr.len() != rows {
            return Err(err(format!(
                "feature {} has {} rows for {rows} frames",
                f.name,
                arr.len()
            )));
        }
        fields.push(Field::new(&f.name, dt, true));
        arrays.push(arr);
        hf.insert(f.name.clone(), feature);
    }
    let meta = HashMap::from([(
        "huggingface".to_string(),
        json!({"info": {"features": Value::Object(hf)}}).to_string(),
    )]);
    write_batch(
        path,
        Arc::new(Schema::new_with_metadata(fields, meta)),
        arrays,
    )
}

/// The episodes table, one row per episode.
#[derive(Default)]
pub(crate) struct EpisodeRows {
    index: Vec<i64>,
    tasks: Vec<String>,
    length: Vec<i64>,
    chunk: Vec<i64>,
    file: Vec<i64>,
    from: Vec<i64>,
    /// Per video feature: each episode's chunk, file, from and to timestamps.
    videos: Vec<(String, VideoRows)>,
}

#[derive(Default)]
struct VideoRows {
    chunk: Vec<i64>,
    file: Vec<i64>,
    from: Vec<f64>,
    to: Vec<f64>,
}

impl EpisodeRows {
    pub fn push(
        &mut self,
        e: usize,
        task: &str,
        len: usize,
        chunk: usize,
        file: usize,
        from: usize,
    ) {
        self.index.push(e as i64);
        self.tasks.push(task.to_string());
        self.length.push(len as i64);
        self.chunk.push(chunk as i64);
        self.file.push(file as i64);
        self.from.push(from as i64);
    }

    /// The next episode's video of feature `key`: its own file, starting at 0 s.
    pub fn push_video(&mut self, key: &str, chunk: usize, file: usize, duration: f64) {
        let rows = match self.videos.iter().position(|(k, _)| k == key) {
            Some(i) => &mut self.videos[i].1,
            None => {
                self.videos.push((key.to_string(), VideoRows::default()));
                &mut self.videos.last_mut().expect("just pushed").1
            }
        };
        rows.chunk.push(chunk as i64);
        rows.file.push(file as i64);
        rows.from.push(0.0);
        rows.to.push(duration);
    }
}

/// `meta/episodes/chunk-000/file-000.parquet`.
pub(crate) fn write_episodes(path: &Path, rows: &EpisodeRows) -> Result<()> {
    let n = rows.index.len();
    let mut tasks = ListBuilder::new(StringBuilder::new()).with_field(element(DataType::Utf8));
    for t in &rows.tasks {
        tasks.values().append_value(t);
        tasks.append(true);
    }
    let to: Vec<i64> = rows
        .from
        .iter()
        .zip(&rows.length)
        .map(|(f, l)| f + l)
        .collect();
    let i64s = |v: &[i64]| -> ArrayRef { Arc::new(Int64Array::from(v.to_vec())) };
    let mut columns: Vec<(String, ArrayRef)> = vec![
        ("episode_index", i64s(&rows.index)),
        ("tasks", Arc::new(tasks.finish())),
        ("length", i64s(&rows.length)),
        ("data/chunk_index", i64s(&rows.chunk)),
        ("data/file_index", i64s(&rows.file)),
        ("dataset_from_index", i64s(&rows.from)),
        ("dataset_to_index", i64s(&to)),
        ("meta/episodes/chunk_index", i64s(&vec![0; n])),
        ("meta/episodes/file_index", i64s(&vec![0; n])),
    ]
    .into_iter()
    .map(|(k, a)| (k.to_string(), a))
    .collect();
    let f64s = |v: &[f64]| -> ArrayRef { Arc::new(Float64Array::from(v.to_vec())) };
    for (key, v) in &rows.videos {
        if v.chunk.len() != n {
            return Err(pq_err(path)(format!(
                "{key}: {} video rows for {n} episodes",
                v.chunk.len()
            )));
        }
        columns.push((format!("videos/{key}/chunk_index"), i64s(&v.chunk)));
        columns.push((format!("videos/{key}/file_index"), i64s(&v.file)));
        columns.push((format!("videos/{key}/from_timestamp"), f64s(&v.from)));
        columns.push((format!("videos/{key}/to_timestamp"), f64s(&v.to)));
    }
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, a)| Field::new(name, a.data_type().clone(), true))
        .collect();
    let arrays = columns.into_iter().map(|(_, a)| a).collect();
    write_batch(path, Arc::new(Schema::new(fields)), arrays)
}

/// `meta/tasks.parquet`: pandas' layout of a frame indexed by the task string with one
/// `task_index` column (LeRobot reads it with `pandas.read_parquet`).
pub(crate) fn write_tasks(path: &Path, tasks: &[String]) -> Result<()> {
    let index: Vec<i64> = (0..tasks.len() as i64).collect();
    let pandas = json!({
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "attributes": {},
        "creator": {"library": "nestdex-lerobot", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.0"
    });
    let schema = Schema::new_with_metadata(
        vec![
            Field::new("task_index", DataType::Int64, true),
            Field::new("__index_level_0__", DataType::LargeUtf8, true),
        ],
        HashMap::from([("pandas".to_string(), pandas.to_string())]),
    );
    let arrays: Vec<ArrayRef> = vec![
        Arc::new(Int64Array::from(index)),
        Arc::new(LargeStringArray::from_iter_values(tasks.iter())),
    ];
    write_batch(path, Arc::new(schema), arrays)
}
