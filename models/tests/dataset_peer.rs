//! Our datasets checked by a third party: `tests/peers/lerobot_check.py` reads them with
//! pyarrow and pandas and compares them to LeRobot's v3.0 layout (what lerobot 0.6.1 loads),
//! recomputing the statistics.
//!
//! The checker runs in `<workspace>/.venv-peers` (or `$QUAMA_PEERS_PYTHON`); a missing one
//! fails the test with the line that installs it.

mod dataset_support;

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Arc;

use arrow_array::RecordBatch;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;

use quama_models::dataset::{write_dataset, DatasetInfo};

use dataset_support::{episodes, FPS_HZ};

const PEERS: &str = "python3 -m venv .venv-peers && .venv-peers/bin/pip install \
    pyarrow==26.0.1 pandas==3.1.1";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("models/ sits in the workspace").into()
}

/// The peers' interpreter, checked to import pyarrow and pandas.
fn peers_python() -> PathBuf {
    let python = std::env::var_os("QUAMA_PEERS_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv-peers/bin/python"));
    assert!(
        python.exists(),
        "test peer pyarrow missing: no interpreter at {}; install with: {PEERS}",
        python.display()
    );
    let ok = Command::new(&python)
        .args(["-c", "import pyarrow, pandas"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "test peer pyarrow/pandas missing from {}: install with: {PEERS}",
        python.display()
    );
    python
}

fn lerobot_check(dir: &Path) -> Output {
    let script = workspace_root().join("tests/peers/lerobot_check.py");
    Command::new(peers_python()).arg(script).arg(dir).output().expect("run lerobot_check.py")
}

fn assert_passes(dir: &Path) -> String {
    let out = lerobot_check(dir);
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "lerobot_check.py refused {}:\n{}{}",
        dir.display(),
        stdout,
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

#[test]
fn lerobot_check_accepts_a_written_dataset() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), &episodes(9, 30, 11), &DatasetInfo::new("xarm6", FPS_HZ)).unwrap();
    let stdout = assert_passes(dir.path());
    assert!(stdout.contains("9 episodes") && stdout.contains("3 tasks"), "{stdout}");
}

#[test]
fn lerobot_check_accepts_rolled_over_data_files() {
    let dir = tempfile::tempdir().unwrap();
    let info = DatasetInfo {
        chunks_size: 2,
        data_files_size_in_mb: 1,
        ..DatasetInfo::new("xarm6", FPS_HZ)
    };
    let summary = write_dataset(dir.path(), &episodes(150, 200, 12), &info).unwrap();
    assert!(summary.data_files.len() >= 2, "{:?}", summary.data_files);
    let stdout = assert_passes(dir.path());
    assert!(stdout.contains(&format!("{} data files", summary.data_files.len())), "{stdout}");
}

/// Damages a written dataset in place.
type Breakage<'a> = dyn Fn(&Path) + 'a;

/// The checker is only worth something if it fails: break one thing at a time.
#[test]
fn lerobot_check_refuses_a_broken_dataset() {
    let info = DatasetInfo::new("xarm6", FPS_HZ);
    let edit_json = |dir: &Path, file: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let path = dir.join(file);
        let mut value: serde_json::Value =
            serde_json::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
        edit(&mut value);
        fs::write(&path, value.to_string()).unwrap();
    };
    let cases: [(&str, &Breakage<'_>); 4] = [
        ("total_frames", &|dir| {
            edit_json(dir, "meta/info.json", &|v| v["total_frames"] = 3.into())
        }),
        ("q50", &|dir| edit_json(dir, "meta/stats.json", &|v| v["action"]["q50"][0] = 1e6.into())),
        ("count", &|dir| {
            edit_json(dir, "meta/stats.json", &|v| {
                v["observation.state"].as_object_mut().unwrap().remove("count");
            })
        }),
        ("index_columns", &|dir| {
            // The same tasks table as a writer that knows nothing of pandas would leave it.
            let path = dir.join("meta/tasks.parquet");
            let file = fs::File::open(&path).unwrap();
            let batches: Vec<RecordBatch> = ParquetRecordBatchReaderBuilder::try_new(file)
                .unwrap()
                .build()
                .unwrap()
                .collect::<Result<_, _>>()
                .unwrap();
            let plain =
                Arc::new(batches[0].schema().as_ref().clone().with_metadata(HashMap::new()));
            let mut writer =
                ArrowWriter::try_new(fs::File::create(&path).unwrap(), plain.clone(), None)
                    .unwrap();
            for batch in batches {
                writer.write(&batch.with_schema(plain.clone()).unwrap()).unwrap();
            }
            writer.close().unwrap();
        }),
    ];
    for (what, break_it) in cases {
        let dir = tempfile::tempdir().unwrap();
        write_dataset(dir.path(), &episodes(3, 10, 14), &info).unwrap();
        assert_passes(dir.path());
        break_it(dir.path());
        let out = lerobot_check(dir.path());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: broken dataset accepted");
        assert!(stderr.contains(what), "{what}: not named in:\n{stderr}");
    }
}
