//! Column names, feature definitions and Arrow schemas shared by the writer and the reader,
//! so that the two cannot drift apart.

use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde_json::{json, Map, Value};

pub(crate) const STATE: &str = "observation.state";
pub(crate) const ENV_STATE: &str = "observation.environment_state";
pub(crate) const ACTION: &str = "action";
pub(crate) const TIMESTAMP: &str = "timestamp";
pub(crate) const FRAME_INDEX: &str = "frame_index";
pub(crate) const EPISODE_INDEX: &str = "episode_index";
pub(crate) const INDEX: &str = "index";
pub(crate) const TASK_INDEX: &str = "task_index";
pub(crate) const TIME_S: &str = "quama.time_s";
pub(crate) const ONSET_TILT_DEG: &str = "quama.onset_tilt_deg";
pub(crate) const SEED: &str = "quama.seed";
pub(crate) const MATERIAL: &str = "quama.material";
pub(crate) const CONTAINER: &str = "quama.container";

pub(crate) const INFO_JSON: &str = "meta/info.json";
pub(crate) const STATS_JSON: &str = "meta/stats.json";
pub(crate) const TASKS_PARQUET: &str = "meta/tasks.parquet";
pub(crate) const EPISODES_DIR: &str = "meta/episodes";
pub(crate) const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";

pub(crate) const STATE_NAMES: [&str; 7] =
    ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg", "quantity_g"];
pub(crate) const ENV_STATE_NAMES: [&str; 2] = ["quantity_g", "target_g"];
pub(crate) const ACTION_NAMES: [&str; 6] =
    ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];

/// Element type of a feature, as `info.json` spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Dtype {
    Float32,
    Int64,
    String,
}

impl Dtype {
    fn name(self) -> &'static str {
        match self {
            Dtype::Float32 => "float32",
            Dtype::Int64 => "int64",
            Dtype::String => "string",
        }
    }

    fn arrow(self) -> DataType {
        match self {
            Dtype::Float32 => DataType::Float32,
            Dtype::Int64 => DataType::Int64,
            Dtype::String => DataType::Utf8,
        }
    }
}

/// One per-frame column of the data files.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Feature {
    pub key: &'static str,
    pub dtype: Dtype,
    /// Values per frame; 1 is a scalar column, more a fixed-size list.
    pub dim: usize,
    pub names: Option<&'static [&'static str]>,
}

/// Every per-frame column, in file order. All are listed in `info.json`: lerobot casts the
/// data files to exactly the listed features, so an unlisted column would fail to load.
pub(crate) const FEATURES: [Feature; 13] = [
    Feature { key: STATE, dtype: Dtype::Float32, dim: 7, names: Some(&STATE_NAMES) },
    Feature { key: ENV_STATE, dtype: Dtype::Float32, dim: 2, names: Some(&ENV_STATE_NAMES) },
    Feature { key: ACTION, dtype: Dtype::Float32, dim: 6, names: Some(&ACTION_NAMES) },
    Feature { key: TIMESTAMP, dtype: Dtype::Float32, dim: 1, names: None },
    Feature { key: FRAME_INDEX, dtype: Dtype::Int64, dim: 1, names: None },
    Feature { key: EPISODE_INDEX, dtype: Dtype::Int64, dim: 1, names: None },
    Feature { key: INDEX, dtype: Dtype::Int64, dim: 1, names: None },
    Feature { key: TASK_INDEX, dtype: Dtype::Int64, dim: 1, names: None },
    Feature { key: TIME_S, dtype: Dtype::Float32, dim: 1, names: None },
    Feature { key: ONSET_TILT_DEG, dtype: Dtype::Float32, dim: 1, names: None },
    Feature { key: SEED, dtype: Dtype::Int64, dim: 1, names: None },
    Feature { key: MATERIAL, dtype: Dtype::String, dim: 1, names: None },
    Feature { key: CONTAINER, dtype: Dtype::String, dim: 1, names: None },
];

/// The features that get statistics: every numeric one (lerobot skips strings).
pub(crate) fn numeric_features() -> impl Iterator<Item = &'static Feature> {
    FEATURES.iter().filter(|f| f.dtype != Dtype::String)
}

/// The child field of every list column; Arrow and HF `datasets` name it "item".
pub(crate) fn item_field(data_type: DataType) -> Arc<Field> {
    Arc::new(Field::new_list_field(data_type, true))
}

pub(crate) fn data_schema() -> SchemaRef {
    let fields: Vec<Field> = FEATURES
        .iter()
        .map(|f| {
            let data_type = if f.dim == 1 {
                f.dtype.arrow()
            } else {
                DataType::FixedSizeList(item_field(f.dtype.arrow()), f.dim as i32)
            };
            Field::new(f.key, data_type, true)
        })
        .collect();
    Arc::new(Schema::new(fields))
}

/// `features` of `info.json`.
pub(crate) fn info_features() -> Value {
    let mut map = Map::new();
    for f in &FEATURES {
        map.insert(
            f.key.to_string(),
            json!({"dtype": f.dtype.name(), "shape": [f.dim], "names": f.names}),
        );
    }
    Value::Object(map)
}

pub(crate) const EP_INDEX: &str = "episode_index";
pub(crate) const EP_TASKS: &str = "tasks";
pub(crate) const EP_LENGTH: &str = "length";
pub(crate) const EP_FROM: &str = "dataset_from_index";
pub(crate) const EP_TO: &str = "dataset_to_index";
pub(crate) const EP_DATA_CHUNK: &str = "data/chunk_index";
pub(crate) const EP_DATA_FILE: &str = "data/file_index";
pub(crate) const EP_META_CHUNK: &str = "meta/episodes/chunk_index";
pub(crate) const EP_META_FILE: &str = "meta/episodes/file_index";
pub(crate) const EP_MATERIAL: &str = "material";
pub(crate) const EP_CONTAINER: &str = "container";
pub(crate) const EP_TARGET: &str = "target_g";
pub(crate) const EP_FINAL: &str = "final_g";
pub(crate) const EP_SEED: &str = "seed";

/// Statistics kept per feature, in `stats.json` and as `stats/<feature>/<stat>` columns.
pub(crate) const STAT_NAMES: [&str; 10] =
    ["min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99", "count"];

pub(crate) fn episodes_schema() -> SchemaRef {
    let mut fields = vec![
        Field::new(EP_INDEX, DataType::Int64, true),
        Field::new(EP_TASKS, DataType::List(item_field(DataType::Utf8)), true),
        Field::new(EP_LENGTH, DataType::Int64, true),
        Field::new(EP_FROM, DataType::Int64, true),
        Field::new(EP_TO, DataType::Int64, true),
        Field::new(EP_DATA_CHUNK, DataType::Int64, true),
        Field::new(EP_DATA_FILE, DataType::Int64, true),
        Field::new(EP_META_CHUNK, DataType::Int64, true),
        Field::new(EP_META_FILE, DataType::Int64, true),
        Field::new(EP_MATERIAL, DataType::Utf8, true),
        Field::new(EP_CONTAINER, DataType::Utf8, true),
        Field::new(EP_TARGET, DataType::Float64, true),
        Field::new(EP_FINAL, DataType::Float64, true),
        Field::new(EP_SEED, DataType::Int64, true),
    ];
    for f in numeric_features() {
        for stat in STAT_NAMES {
            let item = if stat == "count" { DataType::Int64 } else { DataType::Float64 };
            fields.push(Field::new(
                format!("stats/{}/{stat}", f.key),
                DataType::List(item_field(item)),
                true,
            ));
        }
    }
    Arc::new(Schema::new(fields))
}

pub(crate) const TASKS_TASK_INDEX: &str = "task_index";
pub(crate) const TASKS_TASK: &str = "task";

/// What pandas writes for a frame indexed by `task`: without it pandas (and so lerobot)
/// reads the table with a numeric index and task strings become a plain column.
pub(crate) fn pandas_tasks_metadata() -> String {
    json!({
        "index_columns": [TASKS_TASK],
        "column_indexes": [{
            "name": null, "field_name": null, "pandas_type": "unicode",
            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}
        }],
        "columns": [
            {"name": TASKS_TASK_INDEX, "field_name": TASKS_TASK_INDEX, "pandas_type": "int64",
             "numpy_type": "int64", "metadata": null},
            {"name": TASKS_TASK, "field_name": TASKS_TASK, "pandas_type": "unicode",
             "numpy_type": "object", "metadata": null}
        ],
        "creator": {"library": "quama-models", "version": env!("CARGO_PKG_VERSION")},
        "pandas_version": "2.2.3"
    })
    .to_string()
}

pub(crate) fn tasks_schema() -> SchemaRef {
    let metadata: std::collections::HashMap<String, String> =
        [("pandas".to_string(), pandas_tasks_metadata())].into_iter().collect();
    Arc::new(Schema::new_with_metadata(
        vec![
            Field::new(TASKS_TASK_INDEX, DataType::Int64, true),
            Field::new(TASKS_TASK, DataType::Utf8, true),
        ],
        metadata,
    ))
}

/// `data_path` filled in for one file.
pub(crate) fn data_file_path(chunk_index: u64, file_index: u64) -> String {
    format!("data/chunk-{chunk_index:03}/file-{file_index:03}.parquet")
}

pub(crate) fn episodes_file_path(chunk_index: u64, file_index: u64) -> String {
    format!("{EPISODES_DIR}/chunk-{chunk_index:03}/file-{file_index:03}.parquet")
}

/// The columns of a `meta/episodes` row that the reader and the writer both hold: where the
/// episode's frames are, and what it poured.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EpisodeEntry {
    /// Its frames are the global indices `from_index..to_index`.
    pub from_index: i64,
    pub to_index: i64,
    /// The data file they are in.
    pub chunk_index: u64,
    pub file_index: u64,
    pub material: String,
    pub container: String,
    pub target_g: f64,
    pub final_g: f64,
    pub seed: u64,
}

impl EpisodeEntry {
    /// The data file as `(chunk_index, file_index)`, in the order files are written.
    pub fn file(&self) -> (u64, u64) {
        (self.chunk_index, self.file_index)
    }
}
