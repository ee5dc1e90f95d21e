//! Demonstrations on disk in LeRobot's dataset format v3.0, so that the recorded pours can be
//! trained on with lerobot (ACT, Diffusion Policy) as well as with this crate.
//!
//! The layout (see `shared/reference/LEROBOT_FORMAT.md`, measured against lerobot 0.6.1):
//!
//! ```text
//! meta/info.json                            features, totals, fps, paths
//! meta/stats.json                           per-feature min/max/mean/std/quantiles/count
//! meta/tasks.parquet                        task_index, task (the pandas index)
//! meta/episodes/chunk-000/file-000.parquet  one row per episode: ranges, tasks, stats
//! data/chunk-000/file-000.parquet           one row per frame, one row group per episode
//! ```
//!
//! Data files roll over to the next file once one reaches `data_files_size_in_mb`; after
//! `chunks_size` files the chunk index advances.
//!
//! Columns that are ours and not policy inputs carry the [`EXTRA_PREFIX`] prefix: lerobot
//! takes every `observation.*` key as an input. The measured frame time lives there too,
//! since LeRobot's `timestamp` is by definition `frame_index / fps`.
//!
//! [`read_dataset`] gives back the episodes [`write_dataset`] was given, bit for bit.

mod hash;
mod read;
mod schema;
mod stats;
mod write;

use std::path::PathBuf;

pub use hash::dataset_hash;
pub use read::{read_dataset, read_info};
pub use stats::{dataset_stats, FeatureStats};
pub use write::{write_dataset, LeRobotWriter};

/// Prefix of the per-frame columns that are not policy inputs (material, container, seed,
/// measured time).
pub const EXTRA_PREFIX: &str = "quama.";

/// LeRobot's `codebase_version` this module writes and the only one it reads.
pub const CODEBASE_VERSION: &str = "v3.0";

/// How a dataset is laid out: what the caller chooses, and what `info.json` records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetInfo {
    /// `robot_type` in `info.json`, e.g. "xarm6".
    pub robot_type: String,
    /// Frames per second of every episode. LeRobot's `fps` is an integer.
    pub fps_hz: u32,
    /// Files per chunk directory (lerobot: 1000).
    pub chunks_size: u32,
    /// A data file is closed once it holds at least this many megabytes (lerobot: 100).
    pub data_files_size_in_mb: u32,
}

impl DatasetInfo {
    /// lerobot's defaults for chunking and file size.
    pub fn new(robot_type: impl Into<String>, fps_hz: u32) -> Self {
        DatasetInfo {
            robot_type: robot_type.into(),
            fps_hz,
            chunks_size: 1000,
            data_files_size_in_mb: 100,
        }
    }
}

/// What a written or read dataset holds, from `info.json`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetSummary {
    pub info: DatasetInfo,
    pub total_episodes: u64,
    pub total_frames: u64,
    pub total_tasks: u64,
    /// Data files written, in order, relative to the dataset folder.
    pub data_files: Vec<PathBuf>,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("a dataset needs at least one episode")]
    NoEpisodes,
    #[error("episode {episode} has no frames")]
    EmptyEpisode { episode: usize },
    #[error("episode {episode} runs at {episode_fps_hz} fps, the dataset at {dataset_fps_hz} fps")]
    FpsMismatch { episode: usize, episode_fps_hz: f64, dataset_fps_hz: u32 },
    #[error("dataset fps must be at least 1, got {fps_hz}")]
    ZeroFps { fps_hz: u32 },
    #[error("{what} must be at least 1")]
    ZeroSize { what: &'static str },
    #[error("episode {episode} frame {frame}: {feature} is not finite")]
    NonFinite { episode: usize, frame: usize, feature: &'static str },
    #[error("{}: will not write a dataset into a folder that is not empty", path.display())]
    NotEmpty { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(crate::files::FileError),
    #[error("{}: missing; not a LeRobot v3.0 dataset", path.display())]
    Missing { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Parquet { path: PathBuf, source: parquet::errors::ParquetError },
    #[error("{}: {source}", path.display())]
    Arrow { path: PathBuf, source: arrow_schema::ArrowError },
    #[error("{}: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    #[error("{}: codebase_version is {found}, only {CODEBASE_VERSION} is read", path.display())]
    NotV3 { path: PathBuf, found: String },
    #[error("{}: {problem}", path.display())]
    Invalid { path: PathBuf, problem: String },
}

impl DatasetError {
    fn invalid(path: impl Into<PathBuf>, problem: impl Into<String>) -> Self {
        DatasetError::Invalid { path: path.into(), problem: problem.into() }
    }
}
