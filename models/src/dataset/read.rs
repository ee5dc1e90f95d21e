//! Reading a dataset back: every file is checked against the layout the writer produces, so
//! a folder that is not a LeRobot v3.0 dataset (or not one of ours) is refused with an
//! error naming the file, rather than read as something else.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::{
    Array, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch,
    StringArray,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use super::schema::{self, EpisodeEntry, FEATURES};
use super::stats::seed_from_i64;
use super::write::{io, parquet_err};
use super::{DatasetError, DatasetInfo, DatasetSummary, CODEBASE_VERSION};
use crate::demo::{Episode, Frame};
use crate::files;

/// What `meta/info.json` says, and the episode rows of `meta/episodes`.
pub fn read_info(dir: impl AsRef<Path>) -> Result<DatasetSummary, DatasetError> {
    let dir = dir.as_ref();
    let mut summary = read_info_json(dir)?;
    let rows = read_episode_rows(dir, &summary)?;
    let mut files: Vec<(u64, u64)> = rows.iter().map(|r| r.entry.file()).collect();
    files.dedup();
    summary.data_files =
        files.into_iter().map(|(c, f)| PathBuf::from(schema::data_file_path(c, f))).collect();
    Ok(summary)
}

/// The episodes of a dataset written by [`super::write_dataset`], in episode order.
pub fn read_dataset(dir: impl AsRef<Path>) -> Result<Vec<Episode>, DatasetError> {
    let dir = dir.as_ref();
    let summary = read_info_json(dir)?;
    let rows = read_episode_rows(dir, &summary)?;
    let tasks = read_tasks(dir)?;
    check_stats_json(dir)?;
    let fps = f64::from(summary.info.fps_hz);

    let mut episodes = Vec::with_capacity(rows.len());
    let mut start = 0;
    while start < rows.len() {
        let file = rows[start].entry.file();
        let end = start + rows[start..].iter().take_while(|r| r.entry.file() == file).count();
        let path = dir.join(schema::data_file_path(file.0, file.1));
        let data = read_data_file(&path)?;
        let first_index = rows[start].entry.from_index;
        let expected = rows[end - 1].entry.to_index - first_index;
        if data.index.len() as i64 != expected {
            return Err(DatasetError::invalid(
                &path,
                format!(
                    "holds {} frames, {} says episodes {}..{} span {expected}",
                    data.index.len(),
                    schema::EPISODES_DIR,
                    start,
                    end
                ),
            ));
        }
        for row in &rows[start..end] {
            let task_index = tasks.get(&row.task).copied().ok_or_else(|| {
                DatasetError::invalid(
                    dir.join(schema::TASKS_PARQUET),
                    format!("episode {} task {:?} is not listed", row.episode_index, row.task),
                )
            })?;
            let offset = (row.entry.from_index - first_index) as usize;
            let length = (row.entry.to_index - row.entry.from_index) as usize;
            let mut frames = Vec::with_capacity(length);
            for k in 0..length {
                let r = offset + k;
                let consistent = data.index[r] == row.entry.from_index + k as i64
                    && data.episode_index[r] == row.episode_index
                    && data.frame_index[r] == k as i64
                    && data.task_index[r] == task_index;
                if !consistent {
                    return Err(DatasetError::invalid(
                        &path,
                        format!(
                            "row {r}: index {}, episode_index {}, frame_index {}, task_index \
                             {} do not match episode {} frame {k} (index {}, task_index \
                             {task_index})",
                            data.index[r],
                            data.episode_index[r],
                            data.frame_index[r],
                            data.task_index[r],
                            row.episode_index,
                            row.entry.from_index + k as i64
                        ),
                    ));
                }
                frames.push(Frame {
                    timestamp_s: data.time_s[r],
                    onset_tilt_deg: data.onset_tilt_deg[r],
                    state: array(&data.state[r * 7..(r + 1) * 7]),
                    environment_state: array(&data.environment_state[r * 2..(r + 1) * 2]),
                    action: array(&data.action[r * 6..(r + 1) * 6]),
                });
            }
            episodes.push(Episode {
                task: row.task.clone(),
                material: row.entry.material.clone(),
                container: row.entry.container.clone(),
                target_g: row.entry.target_g,
                final_g: row.entry.final_g,
                fps,
                seed: row.entry.seed,
                frames,
            });
        }
        start = end;
    }
    Ok(episodes)
}

fn array<const N: usize>(values: &[f32]) -> [f32; N] {
    let mut out = [0.0; N];
    out.copy_from_slice(values);
    out
}

fn read_info_json(dir: &Path) -> Result<DatasetSummary, DatasetError> {
    let path = dir.join(schema::INFO_JSON);
    let text = read_json_text(&path)?;
    let info: Value = serde_json::from_str(&text)
        .map_err(|source| DatasetError::Json { path: path.clone(), source })?;
    let bad = |problem: String| DatasetError::invalid(&path, problem);
    let version = info.get("codebase_version").and_then(Value::as_str);
    match version {
        Some(CODEBASE_VERSION) => {}
        Some(found) => {
            return Err(DatasetError::NotV3 { path: path.clone(), found: found.to_string() })
        }
        None => return Err(bad("no codebase_version".into())),
    }
    let uint = |key: &str| -> Result<u64, DatasetError> {
        info.get(key)
            .and_then(Value::as_u64)
            .ok_or_else(|| bad(format!("{key} is missing or not a whole number")))
    };
    let small = |key: &str| -> Result<u32, DatasetError> {
        let v = uint(key)?;
        u32::try_from(v)
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| bad(format!("{key} {v} is out of range")))
    };
    let fps_hz = small("fps")?;
    let chunks_size = small("chunks_size")?;
    let data_files_size_in_mb = small("data_files_size_in_mb")?;
    let robot_type = info.get("robot_type").and_then(Value::as_str).unwrap_or_default();
    let data_path = info.get("data_path").and_then(Value::as_str);
    if data_path != Some(schema::DATA_PATH) {
        return Err(bad(format!("data_path {data_path:?} is not {:?}", schema::DATA_PATH)));
    }
    let features = info.get("features").ok_or_else(|| bad("no features".into()))?;
    let expected = schema::info_features();
    for f in &FEATURES {
        let found = features.get(f.key);
        let same =
            |k: &str| found.and_then(|v| v.get(k)) == expected.get(f.key).and_then(|v| v.get(k));
        if !same("dtype") || !same("shape") {
            return Err(bad(format!(
                "feature {} is {}, expected {}",
                f.key,
                found.map_or("missing".to_string(), Value::to_string),
                expected[f.key]
            )));
        }
    }
    Ok(DatasetSummary {
        info: DatasetInfo {
            robot_type: robot_type.to_string(),
            fps_hz,
            chunks_size,
            data_files_size_in_mb,
        },
        total_episodes: uint("total_episodes")?,
        total_frames: uint("total_frames")?,
        total_tasks: uint("total_tasks")?,
        data_files: Vec::new(),
    })
}

/// `meta/stats.json` is not needed to rebuild the episodes, but a dataset without it (or
/// with stats for other features) is not one a policy can be normalised with.
fn check_stats_json(dir: &Path) -> Result<(), DatasetError> {
    let path = dir.join(schema::STATS_JSON);
    let text = read_json_text(&path)?;
    let stats: Value = serde_json::from_str(&text)
        .map_err(|source| DatasetError::Json { path: path.clone(), source })?;
    for f in schema::numeric_features() {
        let feature = stats.get(f.key);
        for stat in schema::STAT_NAMES {
            let len = feature.and_then(|s| s.get(stat)).and_then(Value::as_array).map(Vec::len);
            let want = if stat == "count" { 1 } else { f.dim };
            if len != Some(want) {
                return Err(DatasetError::invalid(
                    &path,
                    format!("{}/{stat} is not a list of {want}", f.key),
                ));
            }
        }
    }
    Ok(())
}

/// One row of `meta/episodes`.
struct EpisodeRow {
    episode_index: i64,
    task: String,
    entry: EpisodeEntry,
}

/// Every row of `meta/episodes`, checked to be episodes 0.. covering frames 0.. without gaps.
fn read_episode_rows(
    dir: &Path,
    summary: &DatasetSummary,
) -> Result<Vec<EpisodeRow>, DatasetError> {
    let mut rows = Vec::new();
    for path in episode_files(dir)? {
        for batch in read_batches(&path)? {
            let ints = |name| column::<Int64Array>(&batch, name, &path);
            let strings = |name| column::<StringArray>(&batch, name, &path);
            let floats = |name| column::<Float64Array>(&batch, name, &path);
            let episode_index = ints(schema::EP_INDEX)?;
            let from = ints(schema::EP_FROM)?;
            let to = ints(schema::EP_TO)?;
            let length = ints(schema::EP_LENGTH)?;
            let chunk = ints(schema::EP_DATA_CHUNK)?;
            let file = ints(schema::EP_DATA_FILE)?;
            let seed = ints(schema::EP_SEED)?;
            let material = strings(schema::EP_MATERIAL)?;
            let container = strings(schema::EP_CONTAINER)?;
            let target = floats(schema::EP_TARGET)?;
            let final_g = floats(schema::EP_FINAL)?;
            let tasks = column::<ListArray>(&batch, schema::EP_TASKS, &path)?;
            for i in 0..batch.num_rows() {
                let ep = episode_index.value(i);
                let bad = |problem: String| DatasetError::invalid(&path, problem);
                let task_list = tasks.value(i);
                let task = task_list
                    .as_any()
                    .downcast_ref::<StringArray>()
                    .filter(|t| !t.is_empty() && t.null_count() == 0)
                    .map(|t| t.value(0).to_string())
                    .ok_or_else(|| bad(format!("episode {ep}: tasks is not a list of strings")))?;
                let expected_index = rows.len() as i64;
                let expected_from = rows.last().map_or(0, |r: &EpisodeRow| r.entry.to_index);
                if ep != expected_index {
                    return Err(bad(format!("episode_index {ep} where {expected_index} is due")));
                }
                if from.value(i) != expected_from
                    || to.value(i) <= from.value(i)
                    || length.value(i) != to.value(i) - from.value(i)
                {
                    return Err(bad(format!(
                        "episode {ep}: frames {}..{} (length {}) do not follow on from {}",
                        from.value(i),
                        to.value(i),
                        length.value(i),
                        expected_from
                    )));
                }
                let (c, f) = (chunk.value(i), file.value(i));
                let previous = rows.last().map_or((0, 0), |r| r.entry.file());
                let (Ok(c), Ok(f)) = (u64::try_from(c), u64::try_from(f)) else {
                    return Err(bad(format!("episode {ep}: data file {c}/{f} is negative")));
                };
                if (c, f) < previous {
                    return Err(bad(format!("episode {ep}: data file {c}/{f} goes back")));
                }
                rows.push(EpisodeRow {
                    episode_index: ep,
                    task,
                    entry: EpisodeEntry {
                        from_index: from.value(i),
                        to_index: to.value(i),
                        chunk_index: c,
                        file_index: f,
                        material: material.value(i).to_string(),
                        container: container.value(i).to_string(),
                        target_g: target.value(i),
                        final_g: final_g.value(i),
                        seed: seed_from_i64(seed.value(i)),
                    },
                });
            }
        }
    }
    let info_path = dir.join(schema::INFO_JSON);
    let frames = rows.last().map_or(0, |r| r.entry.to_index) as u64;
    if rows.len() as u64 != summary.total_episodes || frames != summary.total_frames {
        return Err(DatasetError::invalid(
            info_path,
            format!(
                "total_episodes {} and total_frames {}, {} holds {} and {}",
                summary.total_episodes,
                summary.total_frames,
                schema::EPISODES_DIR,
                rows.len(),
                frames
            ),
        ));
    }
    Ok(rows)
}

/// `meta/episodes/chunk-*/file-*.parquet`, in chunk then file order.
fn episode_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let root = dir.join(schema::EPISODES_DIR);
    let first = dir.join(schema::episodes_file_path(0, 0));
    let sorted_entries = |path: &Path, prefix: &str| -> Result<Vec<PathBuf>, DatasetError> {
        let mut found = Vec::new();
        for entry in fs::read_dir(path).map_err(|e| missing_or_io(&first, e))? {
            let entry = entry.map_err(|source| io(path, source))?;
            if entry.file_name().to_string_lossy().starts_with(prefix) {
                found.push(entry.path());
            }
        }
        found.sort();
        Ok(found)
    };
    let mut files = Vec::new();
    for chunk in sorted_entries(&root, "chunk-")? {
        files.extend(
            sorted_entries(&chunk, "file-")?
                .into_iter()
                .filter(|p| p.extension().is_some_and(|e| e == "parquet")),
        );
    }
    if files.is_empty() {
        return Err(DatasetError::Missing { path: first });
    }
    Ok(files)
}

/// `task` → `task_index` from `meta/tasks.parquet`.
fn read_tasks(dir: &Path) -> Result<HashMap<String, i64>, DatasetError> {
    let path = dir.join(schema::TASKS_PARQUET);
    let mut tasks = HashMap::new();
    for batch in read_batches(&path)? {
        let index = column::<Int64Array>(&batch, schema::TASKS_TASK_INDEX, &path)?;
        let task = column::<StringArray>(&batch, schema::TASKS_TASK, &path)?;
        for i in 0..batch.num_rows() {
            tasks.insert(task.value(i).to_string(), index.value(i));
        }
    }
    Ok(tasks)
}

/// The columns of one data file that make up the episodes, concatenated over row groups.
#[derive(Default)]
struct DataColumns {
    state: Vec<f32>,
    environment_state: Vec<f32>,
    action: Vec<f32>,
    time_s: Vec<f32>,
    onset_tilt_deg: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
}

fn read_data_file(path: &Path) -> Result<DataColumns, DatasetError> {
    let mut data = DataColumns::default();
    for batch in read_batches(path)? {
        data.state.extend_from_slice(fixed_f32(&batch, schema::STATE, 7, path)?);
        data.environment_state.extend_from_slice(fixed_f32(&batch, schema::ENV_STATE, 2, path)?);
        data.action.extend_from_slice(fixed_f32(&batch, schema::ACTION, 6, path)?);
        data.time_s
            .extend_from_slice(column::<Float32Array>(&batch, schema::TIME_S, path)?.values());
        data.onset_tilt_deg.extend_from_slice(
            column::<Float32Array>(&batch, schema::ONSET_TILT_DEG, path)?.values(),
        );
        let ints = |name| column::<Int64Array>(&batch, name, path).map(|a| a.values().to_vec());
        data.frame_index.extend(ints(schema::FRAME_INDEX)?);
        data.episode_index.extend(ints(schema::EPISODE_INDEX)?);
        data.index.extend(ints(schema::INDEX)?);
        data.task_index.extend(ints(schema::TASK_INDEX)?);
    }
    Ok(data)
}

/// The flat values of a fixed-size list column of `dim` float32s.
fn fixed_f32<'a>(
    batch: &'a RecordBatch,
    name: &str,
    dim: usize,
    path: &Path,
) -> Result<&'a [f32], DatasetError> {
    let list = column::<FixedSizeListArray>(batch, name, path)?;
    let values = list.values().as_any().downcast_ref::<Float32Array>();
    match values {
        Some(v)
            if list.value_length() as usize == dim
                && v.len() == list.len() * dim
                && v.null_count() == 0 =>
        {
            Ok(v.values())
        }
        _ => Err(DatasetError::invalid(
            path,
            format!("column {name} is {}, expected {dim} float32 per row", list.data_type()),
        )),
    }
}

/// Column `name` of `batch` as `T`, without nulls.
fn column<'a, T: Array + 'static>(
    batch: &'a RecordBatch,
    name: &str,
    path: &Path,
) -> Result<&'a T, DatasetError> {
    let array = batch
        .column_by_name(name)
        .ok_or_else(|| DatasetError::invalid(path, format!("no column {name}")))?;
    let typed = array.as_any().downcast_ref::<T>().ok_or_else(|| {
        DatasetError::invalid(
            path,
            format!("column {name} is {}, not {}", array.data_type(), std::any::type_name::<T>()),
        )
    })?;
    if array.null_count() > 0 {
        return Err(DatasetError::invalid(path, format!("column {name} has nulls")));
    }
    Ok(typed)
}

fn read_batches(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let file = files::open_capped(path, files::MAX_PARQUET_BYTES).map_err(missing_or_file)?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.with_batch_size(64 * 1024).build())
        .map_err(|source| parquet_err(path, source))?;
    reader
        .collect::<Result<Vec<_>, _>>()
        .map_err(|source| DatasetError::Arrow { path: path.to_path_buf(), source })
}

/// A dataset's JSON metadata, capped in size.
fn read_json_text(path: &Path) -> Result<String, DatasetError> {
    files::read_text_capped(path, files::MAX_JSON_BYTES).map_err(missing_or_file)
}

fn missing_or_file(e: files::FileError) -> DatasetError {
    match e {
        files::FileError::Io { path, source } => missing_or_io(&path, source),
        other => DatasetError::File(other),
    }
}

fn missing_or_io(path: &Path, e: std::io::Error) -> DatasetError {
    if e.kind() == std::io::ErrorKind::NotFound {
        DatasetError::Missing { path: path.to_path_buf() }
    } else {
        io(path, e)
    }
}
