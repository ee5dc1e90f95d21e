//! Writing demonstrations as a LeRobot v3.0 dataset and reading them back.

mod dataset_support;

use std::fs::{self, File};
use std::path::Path;
use std::time::Instant;

use parquet::file::reader::{FileReader, SerializedFileReader};
use quama_models::dataset::{
    dataset_hash, read_dataset, read_info, write_dataset, DatasetError, DatasetInfo, LeRobotWriter,
};
use quama_models::demo::Episode;
use serde_json::Value;

use dataset_support::{episodes, FPS_HZ};

fn info() -> DatasetInfo {
    DatasetInfo::new("xarm6", FPS_HZ)
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&fs::read_to_string(path).unwrap()).unwrap()
}

fn row_groups(path: &Path) -> Vec<i64> {
    let reader = SerializedFileReader::new(File::open(path).unwrap()).unwrap();
    reader.metadata().row_groups().iter().map(|g| g.num_rows()).collect()
}

#[test]
fn episodes_round_trip_bit_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let original = episodes(12, 40, 1);
    let summary = write_dataset(dir.path(), &original, &info()).unwrap();
    assert_eq!(summary.total_episodes, 12);
    assert_eq!(summary.total_tasks, 3);
    assert_eq!(summary.total_frames, original.iter().map(|e| e.frames.len() as u64).sum::<u64>());

    let back = read_dataset(dir.path()).unwrap();
    assert_eq!(back, original);
    // PartialEq takes -0.0 for 0.0: the hash compares bits.
    assert_eq!(dataset_hash(&back), dataset_hash(&original));
    assert_eq!(back[1].seed, u64::MAX - 7, "a seed past i64::MAX survives");
    assert_eq!(read_info(dir.path()).unwrap(), summary);

    // One row group per episode, episodes in order.
    let groups = row_groups(&dir.path().join("data/chunk-000/file-000.parquet"));
    let lengths: Vec<i64> = original.iter().map(|e| e.frames.len() as i64).collect();
    assert_eq!(groups, lengths);
}

#[test]
fn info_json_and_stats_json_describe_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let original = episodes(7, 30, 2);
    write_dataset(dir.path(), &original, &info()).unwrap();
    let frames: usize = original.iter().map(|e| e.frames.len()).sum();

    let info = json(&dir.path().join("meta/info.json"));
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 10);
    assert_eq!(info["total_episodes"], 7);
    assert_eq!(info["total_frames"], frames);
    assert_eq!(info["total_tasks"], 3);
    assert_eq!(info["chunks_size"], 1000);
    assert_eq!(info["data_files_size_in_mb"], 100);
    assert_eq!(info["splits"]["train"], "0:7");
    assert_eq!(info["robot_type"], "xarm6");
    assert!(info["video_path"].is_null());
    assert_eq!(info["data_path"], "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet");
    let features = &info["features"];
    assert_eq!(features["observation.state"]["shape"], serde_json::json!([7]));
    assert_eq!(features["observation.state"]["names"][6], "quantity_g");
    assert_eq!(features["observation.environment_state"]["shape"], serde_json::json!([2]));
    assert_eq!(features["action"]["shape"], serde_json::json!([6]));
    for (key, dtype) in [
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ] {
        assert_eq!(features[key]["dtype"], dtype, "{key}");
        assert_eq!(features[key]["shape"], serde_json::json!([1]), "{key}");
    }
    let inputs: Vec<&String> =
        features.as_object().unwrap().keys().filter(|k| k.starts_with("observation.")).collect();
    assert_eq!(inputs, ["observation.environment_state", "observation.state"]);

    let stats = json(&dir.path().join("meta/stats.json"));
    let state = &stats["observation.state"];
    assert_eq!(state["count"], serde_json::json!([frames]));
    let all =
        |d: usize| original.iter().flat_map(move |e| e.frames.iter().map(move |f| f.state[d]));
    let max_q = all(6).fold(f32::MIN, f32::max);
    let min_x = all(0).fold(f32::MAX, f32::min);
    assert_eq!(state["max"][6].as_f64().unwrap(), f64::from(max_q));
    assert_eq!(state["min"][0].as_f64().unwrap(), f64::from(min_x));
    let mean_y = all(1).map(f64::from).sum::<f64>() / frames as f64;
    assert!((state["mean"][1].as_f64().unwrap() - mean_y).abs() < 1e-9);
    for stat in ["min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99"] {
        assert_eq!(state[stat].as_array().unwrap().len(), 7, "{stat}");
    }
    assert_eq!(stats["index"]["max"][0], (frames - 1) as f64);
    assert_eq!(stats["episode_index"]["max"][0], 6.0);
    assert!(stats.get("quama.material").is_none(), "strings have no statistics");
}

#[test]
fn tasks_table_makes_task_the_pandas_index() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &episodes(4, 10, 3), &info()).unwrap();
    let reader =
        SerializedFileReader::new(File::open(dir.path().join("meta/tasks.parquet")).unwrap())
            .unwrap();
    let kv = reader.metadata().file_metadata().key_value_metadata().unwrap();
    let pandas = kv.iter().find(|kv| kv.key == "pandas").unwrap();
    let pandas: Value = serde_json::from_str(pandas.value.as_deref().unwrap()).unwrap();
    assert_eq!(pandas["index_columns"], serde_json::json!(["task"]));
    let names: Vec<&str> = reader
        .metadata()
        .file_metadata()
        .schema_descr()
        .columns()
        .iter()
        .map(|c| c.name())
        .collect();
    assert_eq!(names, ["task_index", "task"]);
}

#[test]
fn data_files_roll_over_by_size_and_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let original = episodes(270, 200, 4);
    let info = DatasetInfo { chunks_size: 2, data_files_size_in_mb: 1, ..info() };
    let started = Instant::now();
    let summary = write_dataset(dir.path(), &original, &info).unwrap();
    let write_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let back = read_dataset(dir.path()).unwrap();
    let read_s = started.elapsed().as_secs_f64();
    eprintln!(
        "{} episodes, {} frames, {} data files: write {write_s:.3} s, read {read_s:.3} s",
        summary.total_episodes,
        summary.total_frames,
        summary.data_files.len()
    );
    assert_eq!(dataset_hash(&back), dataset_hash(&original));
    assert_eq!(back, original);

    let files: Vec<String> =
        summary.data_files.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    assert!(files.len() >= 3, "{files:?}");
    assert_eq!(files[0], "data/chunk-000/file-000.parquet");
    assert_eq!(files[1], "data/chunk-000/file-001.parquet");
    assert_eq!(files[2], "data/chunk-001/file-000.parquet");
    let limit_bytes = 1024 * 1024;
    for (i, file) in files.iter().enumerate() {
        let size = fs::metadata(dir.path().join(file)).unwrap().len();
        if i + 1 < files.len() {
            assert!(size >= limit_bytes, "{file} closed at {size} bytes");
            // Closed at the first episode past the limit, not later.
            assert!(size < limit_bytes + 200 * 1024, "{file} ran on to {size} bytes");
        }
    }
    let groups: usize = files.iter().map(|f| row_groups(&dir.path().join(f)).len()).sum();
    assert_eq!(groups, 270, "one row group per episode across files");
    assert_eq!(read_info(dir.path()).unwrap().data_files, summary.data_files);
}

#[test]
fn streaming_writer_matches_write_dataset() {
    let original = episodes(5, 20, 5);
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    write_dataset(a.path(), &original, &info()).unwrap();
    let mut writer = LeRobotWriter::create(b.path(), info()).unwrap();
    for ep in &original {
        writer.push(ep).unwrap();
    }
    writer.finish().unwrap();
    for file in ["meta/info.json", "meta/stats.json", "data/chunk-000/file-000.parquet"] {
        assert_eq!(fs::read(a.path().join(file)).unwrap(), fs::read(b.path().join(file)).unwrap());
    }
}

fn written(count: usize) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &episodes(count, 20, 6), &info()).unwrap();
    dir
}

fn path_of(e: &DatasetError) -> &Path {
    match e {
        DatasetError::Missing { path }
        | DatasetError::NotV3 { path, .. }
        | DatasetError::Invalid { path, .. }
        | DatasetError::Parquet { path, .. }
        | DatasetError::Json { path, .. } => path,
        other => panic!("no file named: {other}"),
    }
}

#[test]
fn a_folder_that_is_not_a_v3_dataset_is_refused_naming_the_file() {
    let empty = tempfile::tempdir().unwrap();
    let e = read_dataset(empty.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
    assert!(path_of(&e).ends_with("meta/info.json"));
    assert!(e.to_string().contains("info.json"), "{e}");

    // A v2.1 dataset.
    let dir = written(3);
    let info_path = dir.path().join("meta/info.json");
    let mut info = json(&info_path);
    info["codebase_version"] = "v2.1".into();
    fs::write(&info_path, info.to_string()).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(&e, DatasetError::NotV3 { found, .. } if found == "v2.1"), "{e}");
    assert!(path_of(&e).ends_with("meta/info.json"));

    // Totals that disagree with the episodes.
    info["codebase_version"] = "v3.0".into();
    info["total_frames"] = 1.into();
    fs::write(&info_path, info.to_string()).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Invalid { .. }), "{e}");
    assert!(path_of(&e).ends_with("meta/info.json"));

    // Not JSON.
    fs::write(&info_path, "codebase_version: v3.0").unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Json { .. }), "{e}");

    // A missing data file.
    let dir = written(3);
    let data = dir.path().join("data/chunk-000/file-000.parquet");
    fs::remove_file(&data).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
    assert_eq!(path_of(&e), data);

    // A truncated data file.
    let dir = written(3);
    let data = dir.path().join("data/chunk-000/file-000.parquet");
    let bytes = fs::read(&data).unwrap();
    fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Parquet { .. }), "{e}");
    assert_eq!(path_of(&e), data);

    // A data file of another dataset: frames that are not the episodes' frames.
    let dir = written(3);
    let other = written(4);
    let data = "data/chunk-000/file-000.parquet";
    fs::copy(other.path().join(data), dir.path().join(data)).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Invalid { .. }), "{e}");
    assert_eq!(path_of(&e), dir.path().join(data));

    // No episodes metadata.
    let dir = written(2);
    fs::remove_dir_all(dir.path().join("meta/episodes")).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
    assert!(path_of(&e).ends_with("meta/episodes/chunk-000/file-000.parquet"));

    // Statistics missing a feature, then no statistics at all.
    let dir = written(2);
    let stats_path = dir.path().join("meta/stats.json");
    let mut stats = json(&stats_path);
    stats.as_object_mut().unwrap().remove("action");
    fs::write(&stats_path, stats.to_string()).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Invalid { .. }), "{e}");
    assert!(e.to_string().contains("action/min"), "{e}");
    assert_eq!(path_of(&e), stats_path);
    fs::remove_file(&stats_path).unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(matches!(e, DatasetError::Missing { .. }), "{e}");
    assert_eq!(path_of(&e), stats_path);

    // A tasks table that lacks the episodes' task.
    let dir = written(2);
    let tasks = written(1);
    fs::copy(tasks.path().join("meta/tasks.parquet"), dir.path().join("meta/tasks.parquet"))
        .unwrap();
    let e = read_dataset(dir.path()).unwrap_err();
    assert!(path_of(&e).ends_with("meta/tasks.parquet"), "{e}");
}

#[test]
fn writer_refuses_what_lerobot_could_not_load() {
    let dir = tempfile::tempdir().unwrap();
    let good = episodes(2, 10, 7);
    let fresh = || tempfile::tempdir().unwrap();

    assert!(matches!(write_dataset(fresh().path(), &[], &info()), Err(DatasetError::NoEpisodes)));

    let mut other_fps = good.clone();
    other_fps[1].fps = 50.0;
    assert!(matches!(
        write_dataset(fresh().path(), &other_fps, &info()),
        Err(DatasetError::FpsMismatch { episode: 1, dataset_fps_hz: 10, .. })
    ));

    let mut empty: Vec<Episode> = good.clone();
    empty[0].frames.clear();
    assert!(matches!(
        write_dataset(fresh().path(), &empty, &info()),
        Err(DatasetError::EmptyEpisode { episode: 0 })
    ));

    let mut nan = good.clone();
    nan[1].frames[3].action[2] = f32::NAN;
    assert!(matches!(
        write_dataset(fresh().path(), &nan, &info()),
        Err(DatasetError::NonFinite { episode: 1, frame: 3, feature: "action" })
    ));

    let zero = DatasetInfo { fps_hz: 0, ..info() };
    assert!(matches!(
        write_dataset(fresh().path(), &good, &zero),
        Err(DatasetError::ZeroFps { .. })
    ));

    write_dataset(dir.path(), &good, &info()).unwrap();
    let e = write_dataset(dir.path(), &good, &info()).unwrap_err();
    assert!(matches!(e, DatasetError::NotEmpty { .. }), "{e}");
    assert_eq!(read_dataset(dir.path()).unwrap(), good, "the first dataset is untouched");
}

#[test]
fn dataset_hash_names_the_content() {
    let original = episodes(3, 10, 8);
    let hash = dataset_hash(&original);
    assert_eq!(hash.len(), 64);
    assert!(hash.chars().all(|c| c.is_ascii_hexdigit() && !c.is_ascii_uppercase()));
    assert_eq!(hash, dataset_hash(&original.clone()));

    let changed = |f: &dyn Fn(&mut Vec<Episode>)| {
        let mut eps = original.clone();
        f(&mut eps);
        dataset_hash(&eps)
    };
    assert_ne!(hash, changed(&|e| e[2].seed ^= 1));
    assert_ne!(hash, changed(&|e| e[0].frames[0].state[4] = 0.0), "-0.0 and 0.0 differ");
    assert_ne!(hash, changed(&|e| e[1].frames[5].timestamp_s += 0.001));
    assert_ne!(hash, changed(&|e| e.swap(0, 1)));
    assert_ne!(hash, changed(&|e| e.truncate(2)));
    // Field boundaries are part of the encoding.
    assert_ne!(
        changed(&|e| {
            e[0].material = "ab".into();
            e[0].container = "c".into();
        }),
        changed(&|e| {
            e[0].material = "a".into();
            e[0].container = "bc".into();
        })
    );
}
