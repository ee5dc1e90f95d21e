//! Writing a dataset: episodes stream into data files (one row group each, rolling over by
//! size); the metadata files are written at the end, `info.json` last, so that a folder
//! left by an interrupted write is refused by readers rather than read short.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int64Builder, ListBuilder, StringBuilder};
use arrow_array::{
    ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch, StringArray,
};
use arrow_schema::{DataType, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Value};

use super::schema::{self, item_field, EpisodeEntry};
use super::stats::{self, episode_columns, nominal_timestamp_s, FeatureStats, Placement};
use super::{DatasetError, DatasetInfo, DatasetSummary, CODEBASE_VERSION};
use crate::demo::Episode;

/// Writes `episodes` as a LeRobot v3.0 dataset into `dir`, which must be missing or empty.
pub fn write_dataset(
    dir: impl AsRef<Path>,
    episodes: &[Episode],
    info: &DatasetInfo,
) -> Result<DatasetSummary, DatasetError> {
    if episodes.is_empty() {
        return Err(DatasetError::NoEpisodes);
    }
    let mut writer = LeRobotWriter::create(dir, info.clone())?;
    for episode in episodes {
        writer.push(episode)?;
    }
    writer.finish()
}

/// One episode's row of `meta/episodes`.
struct EpisodeRow {
    task_index: usize,
    entry: EpisodeEntry,
    /// One per numeric feature, in [`schema::numeric_features`] order.
    stats: Vec<FeatureStats>,
}

struct OpenFile {
    path: PathBuf,
    writer: ArrowWriter<BufWriter<File>>,
}

/// A dataset being written one episode at a time, so a recording session need not hold its
/// frames: only the per-frame numbers the dataset's statistics need stay in memory.
pub struct LeRobotWriter {
    dir: PathBuf,
    info: DatasetInfo,
    schema: SchemaRef,
    open: Option<OpenFile>,
    /// Chunk and file index of the data file written now or next.
    chunk_index: u64,
    file_index: u64,
    data_files: Vec<PathBuf>,
    tasks: Vec<String>,
    rows: Vec<EpisodeRow>,
    /// Per numeric feature, per dimension, every value written so far.
    all_values: Vec<Vec<Vec<f64>>>,
    total_frames: i64,
}

impl LeRobotWriter {
    /// Starts a dataset in `dir`, creating it; refuses a folder with anything in it, whose
    /// stale files would otherwise mix with the new ones.
    pub fn create(dir: impl AsRef<Path>, info: DatasetInfo) -> Result<Self, DatasetError> {
        let dir = dir.as_ref().to_path_buf();
        if info.fps_hz == 0 {
            return Err(DatasetError::ZeroFps { fps_hz: info.fps_hz });
        }
        if info.chunks_size == 0 {
            return Err(DatasetError::ZeroSize { what: "chunks_size" });
        }
        if info.data_files_size_in_mb == 0 {
            return Err(DatasetError::ZeroSize { what: "data_files_size_in_mb" });
        }
        match fs::read_dir(&dir) {
            Ok(mut entries) => {
                if entries.next().is_some() {
                    return Err(DatasetError::NotEmpty { path: dir });
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                fs::create_dir_all(&dir).map_err(|source| io(&dir, source))?;
            }
            Err(source) => return Err(io(&dir, source)),
        }
        Ok(LeRobotWriter {
            dir,
            info,
            schema: schema::data_schema(),
            open: None,
            chunk_index: 0,
            file_index: 0,
            data_files: Vec::new(),
            tasks: Vec::new(),
            rows: Vec::new(),
            all_values: schema::numeric_features().map(|f| vec![Vec::new(); f.dim]).collect(),
            total_frames: 0,
        })
    }

    /// Appends one episode as one row group of the current data file.
    pub fn push(&mut self, episode: &Episode) -> Result<(), DatasetError> {
        let index = self.rows.len();
        self.check(index, episode)?;
        let task_index = match self.tasks.iter().position(|t| *t == episode.task) {
            Some(p) => p,
            None => {
                self.tasks.push(episode.task.clone());
                self.tasks.len() - 1
            }
        };
        let at = Placement {
            episode_index: index as i64,
            first_index: self.total_frames,
            task_index: task_index as i64,
            fps_hz: self.info.fps_hz,
        };
        let batch = data_batch(&self.schema, episode, at);
        let (chunk_index, file_index) = (self.chunk_index, self.file_index);
        let limit_bytes = u64::from(self.info.data_files_size_in_mb) * 1024 * 1024;
        let file = self.open_file()?;
        let path = file.path.clone();
        let batch = batch.map_err(|source| DatasetError::Arrow { path: path.clone(), source })?;
        file.writer.write(&batch).map_err(|source| parquet_err(&path, source))?;
        // One row group per episode, as lerobot writes them.
        file.writer.flush().map_err(|source| parquet_err(&path, source))?;
        let full = file.writer.bytes_written() as u64 >= limit_bytes;

        let mut stats = Vec::new();
        for (feature, acc) in schema::numeric_features().zip(self.all_values.iter_mut()) {
            let columns = episode_columns(feature, episode, at);
            stats.push(FeatureStats::of(&columns));
            for (d, values) in columns.into_iter().enumerate() {
                acc[d].extend(values);
            }
        }
        let length = episode.frames.len() as i64;
        self.rows.push(EpisodeRow {
            task_index,
            entry: EpisodeEntry {
                from_index: self.total_frames,
                to_index: self.total_frames + length,
                chunk_index,
                file_index,
                material: episode.material.clone(),
                container: episode.container.clone(),
                target_g: episode.target_g,
                final_g: episode.final_g,
                seed: episode.seed,
            },
            stats,
        });
        self.total_frames += length;
        if full {
            self.close_file()?;
        }
        Ok(())
    }

    /// Writes the metadata files and returns what the dataset holds.
    pub fn finish(mut self) -> Result<DatasetSummary, DatasetError> {
        if self.rows.is_empty() {
            return Err(DatasetError::NoEpisodes);
        }
        self.close_file()?;
        let fs_dir = self.dir.clone();
        let episodes_path = fs_dir.join(schema::episodes_file_path(0, 0));
        let batch = self
            .episodes_batch()
            .map_err(|source| DatasetError::Arrow { path: episodes_path.clone(), source })?;
        write_parquet(&episodes_path, &batch, Vec::new())?;

        let tasks_path = fs_dir.join(schema::TASKS_PARQUET);
        let tasks = self
            .tasks_batch()
            .map_err(|source| DatasetError::Arrow { path: tasks_path.clone(), source })?;
        // Also in the file's key-value metadata, where pyarrow looks for it first.
        let pandas = KeyValue::new("pandas".to_string(), schema::pandas_tasks_metadata());
        write_parquet(&tasks_path, &tasks, vec![pandas])?;

        let mut stats = serde_json::Map::new();
        for (feature, columns) in schema::numeric_features().zip(&self.all_values) {
            stats.insert(feature.key.to_string(), FeatureStats::of(columns).to_json());
        }
        write_json(&fs_dir.join(schema::STATS_JSON), &Value::Object(stats))?;

        let total_episodes = self.rows.len() as u64;
        let info = json!({
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.info.robot_type,
            "total_episodes": total_episodes,
            "total_frames": self.total_frames,
            "total_tasks": self.tasks.len(),
            "chunks_size": self.info.chunks_size,
            "data_files_size_in_mb": self.info.data_files_size_in_mb,
            "fps": self.info.fps_hz,
            "splits": {"train": format!("0:{total_episodes}")},
            "data_path": schema::DATA_PATH,
            "video_path": null,
            "features": schema::info_features(),
        });
        write_json(&fs_dir.join(schema::INFO_JSON), &info)?;
        Ok(DatasetSummary {
            info: self.info,
            total_episodes,
            total_frames: self.total_frames as u64,
            total_tasks: self.tasks.len() as u64,
            data_files: self.data_files,
        })
    }

    fn check(&self, index: usize, episode: &Episode) -> Result<(), DatasetError> {
        if episode.frames.is_empty() {
            return Err(DatasetError::EmptyEpisode { episode: index });
        }
        if episode.fps != f64::from(self.info.fps_hz) {
            return Err(DatasetError::FpsMismatch {
                episode: index,
                episode_fps_hz: episode.fps,
                dataset_fps_hz: self.info.fps_hz,
            });
        }
        for (frame, f) in episode.frames.iter().enumerate() {
            let bad = |feature| DatasetError::NonFinite { episode: index, frame, feature };
            if !f.timestamp_s.is_finite() {
                return Err(bad("timestamp_s"));
            }
            if !f.onset_tilt_deg.is_finite() {
                return Err(bad(schema::ONSET_TILT_DEG));
            }
            if !f.state.iter().all(|v| v.is_finite()) {
                return Err(bad(schema::STATE));
            }
            if !f.environment_state.iter().all(|v| v.is_finite()) {
                return Err(bad(schema::ENV_STATE));
            }
            if !f.action.iter().all(|v| v.is_finite()) {
                return Err(bad(schema::ACTION));
            }
        }
        Ok(())
    }

    /// The data file the next episode goes to, created on first use.
    fn open_file(&mut self) -> Result<&mut OpenFile, DatasetError> {
        if let Some(open) = self.open.take() {
            return Ok(self.open.insert(open));
        }
        let relative = PathBuf::from(schema::data_file_path(self.chunk_index, self.file_index));
        let path = self.dir.join(&relative);
        let out = create_file(&path)?;
        let writer = ArrowWriter::try_new(out, self.schema.clone(), Some(properties(vec![])))
            .map_err(|source| parquet_err(&path, source))?;
        self.data_files.push(relative);
        Ok(self.open.insert(OpenFile { path, writer }))
    }

    /// Closes the current data file, if any; the next episode starts the next file.
    fn close_file(&mut self) -> Result<(), DatasetError> {
        let Some(OpenFile { path, writer }) = self.open.take() else {
            return Ok(());
        };
        let out = writer.into_inner().map_err(|source| parquet_err(&path, source))?;
        out.into_inner()
            .map_err(|e| io(&path, e.into_error()))?
            .sync_all()
            .map_err(|source| io(&path, source))?;
        self.file_index += 1;
        if self.file_index == u64::from(self.info.chunks_size) {
            self.file_index = 0;
            self.chunk_index += 1;
        }
        Ok(())
    }

    fn episodes_batch(&self) -> Result<RecordBatch, arrow_schema::ArrowError> {
        let rows = &self.rows;
        let ints = |f: &dyn Fn(&EpisodeRow) -> i64| -> ArrayRef {
            Arc::new(Int64Array::from_iter_values(rows.iter().map(f)))
        };
        let mut tasks =
            ListBuilder::new(StringBuilder::new()).with_field(item_field(DataType::Utf8));
        for row in rows {
            tasks.values().append_value(&self.tasks[row.task_index]);
            tasks.append(true);
        }
        let mut columns: Vec<ArrayRef> = vec![
            Arc::new(Int64Array::from_iter_values(0..rows.len() as i64)),
            Arc::new(tasks.finish()),
            ints(&|r| r.entry.to_index - r.entry.from_index),
            ints(&|r| r.entry.from_index),
            ints(&|r| r.entry.to_index),
            ints(&|r| r.entry.chunk_index as i64),
            ints(&|r| r.entry.file_index as i64),
            ints(&|_| 0),
            ints(&|_| 0),
            Arc::new(StringArray::from_iter_values(rows.iter().map(|r| &r.entry.material))),
            Arc::new(StringArray::from_iter_values(rows.iter().map(|r| &r.entry.container))),
            Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.entry.target_g))),
            Arc::new(Float64Array::from_iter_values(rows.iter().map(|r| r.entry.final_g))),
            ints(&|r| stats::seed_to_i64(r.entry.seed)),
        ];
        for feature in 0..self.all_values.len() {
            for stat in schema::STAT_NAMES {
                if stat == "count" {
                    let mut list = ListBuilder::new(Int64Builder::new())
                        .with_field(item_field(DataType::Int64));
                    for row in rows {
                        list.values().append_value(row.stats[feature].count as i64);
                        list.append(true);
                    }
                    columns.push(Arc::new(list.finish()));
                } else {
                    let mut list = ListBuilder::new(Float64Builder::new())
                        .with_field(item_field(DataType::Float64));
                    for row in rows {
                        let values = row.stats[feature].by_name(stat).unwrap_or_default();
                        list.values().append_slice(values);
                        list.append(true);
                    }
                    columns.push(Arc::new(list.finish()));
                }
            }
        }
        RecordBatch::try_new(schema::episodes_schema(), columns)
    }

    fn tasks_batch(&self) -> Result<RecordBatch, arrow_schema::ArrowError> {
        RecordBatch::try_new(
            schema::tasks_schema(),
            vec![
                Arc::new(Int64Array::from_iter_values(0..self.tasks.len() as i64)),
                Arc::new(StringArray::from_iter_values(&self.tasks)),
            ],
        )
    }
}

/// The data file rows of one episode.
fn data_batch(
    schema: &SchemaRef,
    ep: &Episode,
    at: Placement,
) -> Result<RecordBatch, arrow_schema::ArrowError> {
    let n = ep.frames.len();
    let list = |dim: usize, values: Vec<f32>| -> Result<ArrayRef, arrow_schema::ArrowError> {
        Ok(Arc::new(FixedSizeListArray::try_new(
            item_field(DataType::Float32),
            dim as i32,
            Arc::new(Float32Array::from(values)),
            None,
        )?))
    };
    let flat = |f: &dyn Fn(&crate::demo::Frame) -> &[f32]| -> Vec<f32> {
        ep.frames.iter().flat_map(|fr| f(fr).iter().copied()).collect()
    };
    let ints = |f: &dyn Fn(usize) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values((0..n).map(f)))
    };
    let columns: Vec<ArrayRef> = vec![
        list(7, flat(&|fr| &fr.state))?,
        list(2, flat(&|fr| &fr.environment_state))?,
        list(6, flat(&|fr| &fr.action))?,
        Arc::new(Float32Array::from_iter_values((0..n).map(|i| nominal_timestamp_s(i, at.fps_hz)))),
        ints(&|i| i as i64),
        ints(&|_| at.episode_index),
        ints(&|i| at.first_index + i as i64),
        ints(&|_| at.task_index),
        Arc::new(Float32Array::from_iter_values(ep.frames.iter().map(|f| f.timestamp_s))),
        Arc::new(Float32Array::from_iter_values(ep.frames.iter().map(|f| f.onset_tilt_deg))),
        ints(&|_| stats::seed_to_i64(ep.seed)),
        Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&ep.material, n))),
        Arc::new(StringArray::from_iter_values(std::iter::repeat_n(&ep.container, n))),
    ];
    RecordBatch::try_new(schema.clone(), columns)
}

/// Snappy, lerobot's (and pyarrow's) default.
fn properties(key_values: Vec<KeyValue>) -> WriterProperties {
    let builder = WriterProperties::builder().set_compression(Compression::SNAPPY);
    let builder = if key_values.is_empty() {
        builder
    } else {
        builder.set_key_value_metadata(Some(key_values))
    };
    builder.build()
}

fn write_parquet(
    path: &Path,
    batch: &RecordBatch,
    key_values: Vec<KeyValue>,
) -> Result<(), DatasetError> {
    let out = create_file(path)?;
    let mut writer = ArrowWriter::try_new(out, batch.schema(), Some(properties(key_values)))
        .map_err(|source| parquet_err(path, source))?;
    writer.write(batch).map_err(|source| parquet_err(path, source))?;
    let out = writer.into_inner().map_err(|source| parquet_err(path, source))?;
    out.into_inner().map_err(|e| io(path, e.into_error()))?;
    Ok(())
}

fn write_json(path: &Path, value: &Value) -> Result<(), DatasetError> {
    let mut out = create_file(path)?;
    serde_json::to_writer_pretty(&mut out, value)
        .map_err(|source| DatasetError::Json { path: path.to_path_buf(), source })?;
    out.write_all(b"\n").map_err(|source| io(path, source))?;
    out.into_inner().map_err(|e| io(path, e.into_error()))?;
    Ok(())
}

fn create_file(path: &Path) -> Result<BufWriter<File>, DatasetError> {
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(|source| io(parent, source))?;
    }
    File::create(path).map(BufWriter::new).map_err(|source| io(path, source))
}

pub(crate) fn io(path: &Path, source: std::io::Error) -> DatasetError {
    DatasetError::Io { path: path.to_path_buf(), source }
}

pub(crate) fn parquet_err(path: &Path, source: parquet::errors::ParquetError) -> DatasetError {
    DatasetError::Parquet { path: path.to_path_buf(), source }
}
