"""Checks a `ropeline export lerobot` folder the way lerobot reads it (pyarrow, pandas and, where
it is installed, Hugging Face `datasets`) against what the test read from the store.

usage: check_export.py EXPORT_DIR EXPECTED_JSON

EXPECTED_JSON (written by tests/lerobot_export.rs from the store) holds the export's options,
the tasks, and per store episode its transitions in step order; `rgb_dir` holds the raw RGB
bytes of each episode's first and last before image, `<transition_id>.rgb`. Any failed check
raises; the last line printed is `ok` or the reason the `datasets` part was skipped, then `ok`.
"""

import glob
import io
import json
import math
import os
import re
import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

DEFAULT_FEATURES = ["timestamp", "frame_index", "episode_index", "index", "task_index"]
FLAGS = ["pick_missed_rope", "barely_moved", "rope_left_workspace", "frozen_frame", "slipped"]


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def main(root, expected_path):
    exp = json.load(open(expected_path))
    info = json.load(open(os.path.join(root, "meta/info.json")))

    # --- meta/info.json
    check(info["codebase_version"] == "v3.0", f"codebase_version {info['codebase_version']}")
    for key in ["fps", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
                "data_files_size_in_mb", "data_path", "splits", "features"]:
        check(key in info, f"info.json lacks {key}")
    check(isinstance(info["fps"], int) and info["fps"] > 0, "fps is a positive integer")
    check(info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", info["data_path"])
    episodes_exp = exp["episodes"]
    n_frames = sum(len(e["transitions"]) for e in episodes_exp)
    check(info["total_episodes"] == len(episodes_exp), f"total_episodes {info['total_episodes']} != {len(episodes_exp)}")
    check(info["total_frames"] == n_frames, f"total_frames {info['total_frames']} != {n_frames}")
    check(info["total_tasks"] == len(exp["tasks"]), "total_tasks")
    check(info["chunks_size"] == exp["chunks_size"], "chunks_size")
    check(math.isclose(info["data_files_size_in_mb"], exp["data_file_size_mb"]), "data_files_size_in_mb")
    check(info["robot_type"] == exp["robot_type"], f"robot_type {info['robot_type']}")
    feats = info["features"]
    for name, ft in feats.items():
        check({"dtype", "shape", "names"} <= set(ft), f"feature {name} lacks dtype/shape/names: {ft}")
    for name in DEFAULT_FEATURES:
        check(feats[name]["shape"] == [1], f"{name} shape")
    check(feats["timestamp"]["dtype"] == "float32", "timestamp is float32")
    for name in DEFAULT_FEATURES[1:]:
        check(feats[name]["dtype"] == "int64", f"{name} is int64")
    h, w = exp["height"], exp["width"]
    img = feats["observation.image"]
    check(img["dtype"] == "image" and img["shape"] == [h, w, 3], f"image feature {img}")
    check(img["names"] == ["height", "width", "channels"], "image names")
    check(feats["action"]["dtype"] == "float32", "action dtype")
    check(feats["action"]["shape"] == [4] and feats["action"]["names"] == ["pick_x_px", "pick_y_px", "theta_rad", "length_m"],
          f"action feature {feats['action']}")
    for c in ["pick_class", "theta_bin", "length_bin"]:
        check(feats[f"action.{c}"]["dtype"] == "int64", c)
    for f in FLAGS:
        check(feats[f"quality.{f}"]["dtype"] == "bool", f)

    # --- data files: names, sizes, schema, index order
    files = sorted(glob.glob(os.path.join(root, "data", "*", "*.parquet")))
    check(len(files) == exp["expect_data_files_at_least"] or len(files) > exp["expect_data_files_at_least"],
          f"{len(files)} data files, expected at least {exp['expect_data_files_at_least']}")
    per_chunk = {}
    tables = []
    file_of_row = []
    for path in files:
        rel = os.path.relpath(path, root)
        m = re.fullmatch(r"data/chunk-(\d{3})/file-(\d{3})\.parquet", rel)
        check(m, f"data file name {rel}")
        chunk, fidx = int(m.group(1)), int(m.group(2))
        per_chunk.setdefault(chunk, []).append(fidx)
        t = pq.read_table(path)
        schema = t.schema
        check(schema.field("observation.image").type == pa.struct([("bytes", pa.binary()), ("path", pa.string())]),
              f"{rel}: image type {schema.field('observation.image').type}")
        check(schema.field("timestamp").type == pa.float32(), "timestamp type")
        for name in DEFAULT_FEATURES[1:]:
            check(schema.field(name).type == pa.int64(), f"{name} type")
        check(pa.types.is_fixed_size_list(schema.field("action").type) and schema.field("action").type.value_type == pa.float32(),
              f"action type {schema.field('action').type}")
        check(set(schema.names) == set(feats), f"{rel}: columns {schema.names} != features {sorted(feats)}")
        hf = json.loads(schema.metadata[b"huggingface"])
        check(hf["info"]["features"]["observation.image"] == {"_type": "Image"}, "huggingface metadata")
        md = pq.read_metadata(path)
        eps_in_file = len(set(t.column("episode_index").to_pylist()))
        check(md.num_row_groups == eps_in_file, f"{rel}: one row group per episode")
        size_mb = os.path.getsize(path) / (1024 * 1024)
        if eps_in_file > 1:
            check(size_mb <= exp["data_file_size_mb"] * 1.05, f"{rel} is {size_mb:.3f} MB, over the limit")
        tables.append(t)
        file_of_row += [(chunk, fidx)] * t.num_rows
    for chunk, fs in per_chunk.items():
        check(sorted(fs) == list(range(len(fs))), f"chunk {chunk} files {fs}")
        check(len(fs) <= exp["chunks_size"], f"chunk {chunk} holds {len(fs)} files")
    check(sorted(per_chunk) == list(range(len(per_chunk))), "chunks are numbered from 0")
    data = pa.concat_tables(tables)
    df = data.drop_columns(["observation.image"]).to_pandas()
    check(len(df) == n_frames, f"{len(df)} rows")
    check((df["index"].to_numpy() == np.arange(n_frames)).all(), "index runs 0..N-1 in file order")
    check((np.diff(df["episode_index"].to_numpy()) >= 0).all(), "episode_index never decreases")
    check(np.allclose(df["timestamp"], df["frame_index"] / info["fps"]), "timestamp = frame_index / fps")

    # --- meta/tasks.parquet (pandas, as lerobot's load_tasks reads it)
    tasks = pd.read_parquet(os.path.join(root, "meta/tasks.parquet"))
    check(tasks.index.name == "task", f"tasks index {tasks.index.name}")
    check(list(tasks.index) == exp["tasks"], f"tasks {list(tasks.index)}")
    check(list(tasks["task_index"]) == list(range(len(exp["tasks"]))), "task_index")

    # --- meta/episodes (pandas)
    eps = pd.read_parquet(os.path.join(root, "meta/episodes/chunk-000/file-000.parquet"))
    for col in ["episode_index", "tasks", "length", "dataset_from_index", "dataset_to_index",
                "data/chunk_index", "data/file_index", "meta/episodes/chunk_index", "meta/episodes/file_index"]:
        check(col in eps.columns, f"episodes lack {col}")
    check(list(eps["episode_index"]) == list(range(len(eps))), "episode_index 0..E-1")
    check(eps["dataset_from_index"].iloc[0] == 0 and eps["dataset_to_index"].iloc[-1] == n_frames, "episodes cover 0..N")
    check((eps["dataset_from_index"].to_numpy()[1:] == eps["dataset_to_index"].to_numpy()[:-1]).all(), "episodes tile the index")
    check((eps["length"] == eps["dataset_to_index"] - eps["dataset_from_index"]).all(), "length = to - from")
    by_id = {e["episode_id"]: e for e in episodes_exp}
    check(set(eps["ropeline/episode_id"]) == set(by_id), "the store's episodes, each once")
    for _, ep in eps.iterrows():
        i, lo, hi = int(ep["episode_index"]), int(ep["dataset_from_index"]), int(ep["dataset_to_index"])
        rows = df.iloc[lo:hi]
        check((rows["episode_index"] == i).all(), f"episode {i} rows")
        check(list(rows["frame_index"]) == list(range(hi - lo)), f"episode {i} frame_index")
        check(set(file_of_row[lo:hi]) == {(int(ep["data/chunk_index"]), int(ep["data/file_index"]))},
              f"episode {i}: data/chunk_index, data/file_index name its file")
        check(len(ep["tasks"]) == 1, "one task an episode")
        task = ep["tasks"][0]
        check((rows["task_index"] == int(tasks.loc[task].task_index)).all(), f"episode {i}: task_index is its task's")
        e = by_id[ep["ropeline/episode_id"]]
        check(task == e["task"] and ep["ropeline/split"] == e["split"] and ep["ropeline/round"] == e["round"], f"episode {i} meta")
        tr = e["transitions"]
        check(hi - lo == len(tr), f"episode {i} length {hi - lo} != {len(tr)}")
        check(list(rows["transition_id"]) == [t["transition_id"] for t in tr], f"episode {i}: transitions in step order")
        act = np.stack(rows["action"].to_numpy())
        check(np.allclose(act, np.array([t["action"] for t in tr], dtype=np.float32), rtol=1e-6, atol=1e-6), f"episode {i} actions")
        for c in ["pick_class", "theta_bin", "length_bin"]:
            check(list(rows[f"action.{c}"]) == [t[c] for t in tr], f"episode {i} {c}")
        for f in FLAGS:
            check(list(rows[f"quality.{f}"]) == [t[f] for t in tr], f"episode {i} {f}")
        # First and last images, decoded, equal the store's frames.
        for row in [lo, hi - 1]:
            tid = df["transition_id"].iloc[row]
            cell = data.column("observation.image")[row].as_py()
            check(cell["bytes"][:8] == b"\x89PNG\r\n\x1a\n", "PNG bytes")
            im = Image.open(io.BytesIO(cell["bytes"]))
            check(im.mode == "RGB" and im.size == (w, h), f"{tid}: image {im.mode} {im.size}")
            want = open(os.path.join(exp["rgb_dir"], f"{tid}.rgb"), "rb").read()
            check(im.tobytes() == want, f"{tid}: image differs from the store's frame")
    # splits are ranges of episodes in order
    split_of = list(eps["ropeline/split"])
    for name, rng in info["splits"].items():
        a, b = map(int, rng.split(":"))
        check(split_of[a:b] == [name] * (b - a), f"split {name} {rng}")
    check(sum(int(r.split(":")[1]) - int(r.split(":")[0]) for r in info["splits"].values()) == len(eps), "splits cover the episodes")

    # --- meta/stats.json against the data
    stats = json.load(open(os.path.join(root, "meta/stats.json")))
    for name, ft in feats.items():
        if ft["dtype"] == "string":
            check(name not in stats, f"no stats for string {name}")
            continue
        s = stats[name]
        check({"mean", "std", "min", "max", "count"} <= set(s), f"stats of {name}")
        check(s["count"] == [n_frames], f"count of {name}")
        if ft["dtype"] == "image":
            pixels = np.stack([np.asarray(Image.open(io.BytesIO(c["bytes"])), dtype=np.float64) / 255.0
                               for c in data.column("observation.image").to_pylist()])
            for k, fn in [("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max)]:
                got = np.array(s[k])
                check(got.shape == (3, 1, 1), f"image {k} shape {got.shape}")
                want = fn(pixels, axis=(0, 1, 2)).reshape(3, 1, 1)
                check(np.allclose(got, want, atol=1e-9), f"image {k} {got.ravel()} != {want.ravel()}")
            continue
        col = np.stack(df[name].to_numpy()).astype(np.float64).reshape(n_frames, -1)
        for k, fn in [("mean", np.mean), ("std", np.std), ("min", np.min), ("max", np.max)]:
            got = np.array(s[k], dtype=np.float64)
            check(got.shape == tuple(ft["shape"]), f"{name} {k} shape")
            check(np.allclose(got, fn(col, axis=0), rtol=1e-6, atol=1e-6), f"{name} {k}")

    # --- Hugging Face datasets, where it installed
    try:
        import datasets
    except Exception as e:  # noqa: BLE001
        print(f"datasets: skipped, not installed in this environment ({e})")
    else:
        ds = datasets.Dataset.from_parquet(files)
        check(isinstance(ds.features["observation.image"], datasets.Image), f"datasets sees {ds.features['observation.image']}")
        check(len(ds) == n_frames, "datasets rows")
        first = ds[0]
        check(first["observation.image"].size == (w, h), "datasets decodes the image")
        check(first["index"] == 0 and first["transition_id"] == df["transition_id"].iloc[0], "datasets row 0")
        # What lerobot's reader does: features from info.json (get_hf_features_from_features).
        hf = {}
        for name, ft in feats.items():
            if ft["dtype"] == "image":
                hf[name] = datasets.Image()
            elif ft["shape"] == [1]:
                hf[name] = datasets.Value(dtype=ft["dtype"])
            else:
                hf[name] = datasets.Sequence(length=ft["shape"][0], feature=datasets.Value(dtype=ft["dtype"]))
        typed = datasets.Dataset.from_parquet(files, features=datasets.Features(hf))
        check(len(typed) == n_frames and typed[n_frames - 1]["index"] == n_frames - 1, "datasets with lerobot's features")
        meta = datasets.Dataset.from_parquet(sorted(glob.glob(os.path.join(root, "meta/episodes/*/*.parquet"))))
        check(len(meta) == len(eps) and meta[len(eps) - 1]["dataset_to_index"] == n_frames, "datasets reads the episodes")
        print(f"datasets {datasets.__version__}: checked")
    print("ok")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
