#!/usr/bin/env python3
"""Checks a dataset folder against LeRobot's dataset format v3.0 the way lerobot 0.6.1 reads
it (shared/reference/LEROBOT_FORMAT.md), with pyarrow and pandas only: lerobot itself needs
torch, which a GPU-less CI should not install.

Usage: lerobot_check.py DIR
Prints one line per problem to stderr and exits 1 if there is any; exits 0 with a summary.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

STATS = ["min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99", "count"]
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
INDEX_FEATURES = {
    "timestamp": "float32",
    "frame_index": "int64",
    "episode_index": "int64",
    "index": "int64",
    "task_index": "int64",
}
NUMERIC = {"float32", "float64", "int64", "int32", "bool"}
REQUIRED_EPISODE_COLUMNS = [
    "episode_index",
    "dataset_from_index",
    "dataset_to_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
]


class Check:
    def __init__(self):
        self.problems = []

    def that(self, ok, message):
        if not ok:
            self.problems.append(message)
        return ok


def close(a, b, scale):
    """Equal to float64 rounding of values as large as `scale` (seeds reach 2**63)."""
    return np.allclose(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64),
                       rtol=1e-6, atol=1e-6 + 1e-12 * scale, equal_nan=False)


def recompute(values):
    """lerobot's statistics of a (frames, dims) array, with exact quantiles."""
    v = values.astype(np.float64)
    out = {
        "min": v.min(axis=0),
        "max": v.max(axis=0),
        "mean": v.mean(axis=0),
        "std": v.std(axis=0),
        "count": np.array([len(v)]),
    }
    for name, q in QUANTILES.items():
        out[name] = np.quantile(v, q, axis=0)
    return out


def compare_stats(check, where, stored, values, shape):
    want = recompute(values)
    for stat in STATS:
        got = stored.get(stat)
        if not check.that(got is not None, f"{where}: no {stat}"):
            continue
        got = np.asarray(got)
        expected_shape = [1] if stat == "count" else shape
        check.that(list(got.shape) == expected_shape,
                   f"{where}: {stat} has shape {list(got.shape)}, expected {expected_shape}")
        if stat == "count":
            check.that(int(got[0]) == len(values), f"{where}: count {got} for {len(values)} frames")
        elif got.shape == want[stat].shape:
            scale = float(np.abs(values.astype(np.float64)).max(initial=0.0))
            check.that(close(got, want[stat], scale),
                       f"{where}: {stat} {got.tolist()} but recomputed {want[stat].tolist()}")


def column_values(table, key):
    """A feature's column as a (rows, dims) numpy array."""
    col = table.column(key).combine_chunks()
    if pa.types.is_fixed_size_list(col.type):
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
    return col.to_numpy(zero_copy_only=False).reshape(len(col), 1)


def main(root):
    check = Check()
    info = json.loads((root / "meta/info.json").read_text())

    # info.json
    check.that(info.get("codebase_version") == "v3.0",
               f"codebase_version {info.get('codebase_version')!r}")
    for key in ["fps", "features", "total_episodes", "total_frames", "total_tasks",
                "chunks_size", "data_files_size_in_mb", "data_path", "robot_type", "splits"]:
        check.that(key in info, f"info.json: no {key}")
    check.that("video_path" in info and info["video_path"] is None, "info.json: video_path not null")
    check.that(info.get("data_path") == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
               f"info.json: data_path {info.get('data_path')!r}")
    fps = info["fps"]
    check.that(isinstance(fps, int) and fps > 0, f"info.json: fps {fps!r}")
    features = info["features"]
    for key, ft in features.items():
        check.that(set(ft) >= {"dtype", "shape", "names"}, f"feature {key}: keys {sorted(ft)}")
        check.that(isinstance(ft.get("shape"), list), f"feature {key}: shape {ft.get('shape')!r}")
    for key, dtype in INDEX_FEATURES.items():
        ft = features.get(key)
        check.that(ft is not None and ft["dtype"] == dtype and ft["shape"] == [1],
                   f"index feature {key}: {ft}")
    for key, dim in [("observation.state", 7), ("observation.environment_state", 2), ("action", 6)]:
        ft = features.get(key)
        check.that(ft is not None and ft["dtype"] == "float32" and ft["shape"] == [dim],
                   f"feature {key}: {ft}")
    inputs = sorted(k for k in features if k.startswith("observation."))
    check.that(inputs == ["observation.environment_state", "observation.state"],
               f"policy inputs (observation.*) are {inputs}")

    # tasks.parquet: task strings as the pandas index.
    tasks_path = root / "meta/tasks.parquet"
    pandas_meta = pq.read_schema(tasks_path).pandas_metadata or {}
    check.that(pandas_meta.get("index_columns") == ["task"],
               f"tasks.parquet: pandas index_columns {pandas_meta.get('index_columns')!r}")
    tasks = pd.read_parquet(tasks_path)
    check.that(tasks.index.name == "task", f"tasks.parquet: index is {tasks.index.name!r}")
    check.that(all(isinstance(t, str) for t in tasks.index),
               f"tasks.parquet: task index values are {[type(t).__name__ for t in tasks.index][:3]}")
    check.that(list(tasks.columns) == ["task_index"], f"tasks.parquet: columns {list(tasks.columns)}")
    check.that(sorted(tasks["task_index"].tolist()) == list(range(len(tasks))),
               "tasks.parquet: task_index is not 0..n")
    check.that(len(tasks) == info["total_tasks"],
               f"total_tasks {info['total_tasks']}, tasks.parquet has {len(tasks)}")
    task_of_index = {int(i): t for t, i in tasks["task_index"].items()}

    # meta/episodes
    ep_files = sorted((root / "meta/episodes").glob("chunk-*/file-*.parquet"))
    check.that(ep_files, "meta/episodes: no files")
    episodes = pa.concat_tables([pq.read_table(p) for p in ep_files]).to_pandas()
    for col in REQUIRED_EPISODE_COLUMNS:
        check.that(col in episodes.columns, f"meta/episodes: no column {col}")
    if check.problems:
        return check
    n_episodes = len(episodes)
    check.that(n_episodes == info["total_episodes"],
               f"total_episodes {info['total_episodes']}, meta/episodes has {n_episodes}")
    check.that(info["splits"] == {"train": f"0:{n_episodes}"}, f"splits {info['splits']}")
    check.that(episodes["episode_index"].tolist() == list(range(n_episodes)),
               "meta/episodes: episode_index is not 0..n in order")
    frm = episodes["dataset_from_index"].to_numpy()
    to = episodes["dataset_to_index"].to_numpy()
    check.that(frm[0] == 0 and (frm[1:] == to[:-1]).all() and (to > frm).all(),
               "meta/episodes: dataset_from/to_index ranges are not contiguous from 0")
    check.that((episodes["length"].to_numpy() == to - frm).all(),
               "meta/episodes: length != dataset_to_index - dataset_from_index")
    check.that(int(to[-1]) == info["total_frames"],
               f"total_frames {info['total_frames']}, episodes end at {to[-1]}")
    for i, ts in enumerate(episodes["tasks"]):
        ok = len(ts) >= 1 and all(isinstance(t, str) and t in tasks.index for t in ts)
        check.that(ok, f"episode {i}: tasks {list(ts)} not in tasks.parquet")

    # data files
    files = list(dict.fromkeys(zip(episodes["data/chunk_index"], episodes["data/file_index"])))
    limit_bytes = info["data_files_size_in_mb"] * 1024 * 1024
    tables = []
    for n, (c, f) in enumerate(files):
        path = root / info["data_path"].format(chunk_index=c, file_index=f)
        if not check.that(path.exists(), f"{path}: missing"):
            continue
        check.that(c < 10**6 and f < info["chunks_size"], f"{path}: file index past chunks_size")
        pf = pq.ParquetFile(path)
        in_file = episodes[(episodes["data/chunk_index"] == c) & (episodes["data/file_index"] == f)]
        groups = [pf.metadata.row_group(g).num_rows for g in range(pf.metadata.num_row_groups)]
        check.that(groups == in_file["length"].tolist(),
                   f"{path}: row groups {groups[:5]}... are not one per episode")
        if n + 1 < len(files):
            check.that(path.stat().st_size >= limit_bytes * 0.9,
                       f"{path}: rolled over at {path.stat().st_size} bytes, limit {limit_bytes}")
        schema = pf.schema_arrow
        for key, dim in [("observation.state", 7), ("observation.environment_state", 2), ("action", 6)]:
            t = schema.field(key).type if key in schema.names else None
            check.that(t == pa.list_(pa.field("item", pa.float32()), dim),
                       f"{path}: {key} is {t}, expected fixed_size_list<item: float>[{dim}]")
        check.that(sorted(schema.names) == sorted(features),
                   f"{path}: columns {sorted(schema.names)} are not the features {sorted(features)}")
        tables.append(pq.read_table(path))
    if check.problems:
        return check
    data = pa.concat_tables(tables)
    n_frames = data.num_rows
    check.that(n_frames == info["total_frames"],
               f"total_frames {info['total_frames']}, data files hold {n_frames}")
    index = data.column("index").to_numpy()
    check.that((index == np.arange(n_frames)).all(), "index is not contiguous from 0 in file order")
    ep_col = data.column("episode_index").to_numpy()
    frame_index = data.column("frame_index").to_numpy()
    task_index = data.column("task_index").to_numpy()
    timestamp = data.column("timestamp").to_numpy()
    for key, dtype in INDEX_FEATURES.items():
        check.that(str(data.column(key).type) == {"float32": "float", "int64": "int64"}[dtype],
                   f"{key} is {data.column(key).type}")
    expected_ts = (frame_index / fps).astype(np.float32)
    check.that(np.array_equal(timestamp, expected_ts), "timestamp != frame_index / fps")
    per_frame_extra = [k for k in features if features[k]["dtype"] == "string"]
    for i, row in episodes.iterrows():
        a, b = int(row["dataset_from_index"]), int(row["dataset_to_index"])
        check.that((ep_col[a:b] == i).all(), f"episode {i}: rows {a}..{b} hold other episode_index")
        check.that((frame_index[a:b] == np.arange(b - a)).all(),
                   f"episode {i}: frame_index is not 0..{b - a}")
        tasks_here = {task_of_index.get(int(t)) for t in np.unique(task_index[a:b])}
        check.that(tasks_here <= set(row["tasks"]),
                   f"episode {i}: task_index names {tasks_here}, episode lists {list(row['tasks'])}")
        for key in per_frame_extra:
            values = set(data.column(key).slice(a, b - a).to_pylist())
            check.that(len(values) == 1, f"episode {i}: {key} varies within the episode")
        for key in ["material", "container"]:
            prefixed = [k for k in per_frame_extra if k.endswith("." + key)]
            if key in episodes.columns and prefixed:
                values = set(data.column(prefixed[0]).slice(a, b - a).to_pylist())
                check.that(values == {row[key]}, f"episode {i}: {prefixed[0]} {values} != {row[key]}")

    # stats
    stats = json.loads((root / "meta/stats.json").read_text())
    numeric = [k for k, ft in features.items() if ft["dtype"] in NUMERIC]
    check.that(sorted(stats) == sorted(numeric),
               f"stats.json has {sorted(stats)}, numeric features are {sorted(numeric)}")
    values = {k: column_values(data, k) for k in numeric}
    for key in numeric:
        if key in stats:
            check.that(sorted(stats[key]) == sorted(STATS), f"stats.json {key}: keys {sorted(stats[key])}")
            compare_stats(check, f"stats.json {key}", stats[key], values[key], features[key]["shape"])
    for key in numeric:
        cols = {s: f"stats/{key}/{s}" for s in STATS}
        missing = [c for c in cols.values() if c not in episodes.columns]
        if not check.that(not missing, f"meta/episodes: no {missing}"):
            continue
        for i, row in episodes.iterrows():
            a, b = int(row["dataset_from_index"]), int(row["dataset_to_index"])
            stored = {s: row[c] for s, c in cols.items()}
            compare_stats(check, f"episode {i} stats/{key}", stored, values[key][a:b],
                          features[key]["shape"])
            if len(check.problems) > 50:
                return check

    check.summary = f"{n_episodes} episodes, {n_frames} frames, {len(tasks)} tasks, {len(files)} data files"
    return check


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: lerobot_check.py DIR")
    result = main(Path(sys.argv[1]))
    for problem in result.problems:
        print(f"lerobot_check: {problem}", file=sys.stderr)
    if result.problems:
        sys.exit(1)
    print(f"lerobot_check: ok: {result.summary}")
