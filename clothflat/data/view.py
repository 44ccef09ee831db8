"""A one-camera view of a clothflat dataset for stock LeRobot policies (TD-MPC, ACT, diffusion).

Stock policies take every `observation.*` feature as an input, allow one image (TD-MPC) and read
`observation.state` by that name. A view keeps one camera as `observation.image`, a state vector
`observation.state` = [normalised coverage, step / 20] (what the top-down cloth mask shows and the
clock: nothing privileged; LeRobot loads a length-1 feature as a scalar, so the clock also keeps it a
vector), and the action, reward, done and bookkeeping columns; it drops the other cameras and flags. It is written
by copying encoded bytes (PNG images untouched, same files and row groups), so a view of `small` takes
seconds, and stock `LeRobotDataset` reads it.
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets.io_utils import load_info, load_stats, write_info, write_stats

from clothflat.data.concat import HF_METADATA
from clothflat.jsonfiles import read_json

IMAGE, STATE, NC = "observation.image", "observation.state", "observation.nc"
STATE_NAMES = ["nc", "step_fraction"]
CLOCK_STEPS = 20  # the clock's scale: the paper's episode length
KEPT = ("action", "next.reward", "next.done", "next.mispick", "policy_index", "timestamp", "frame_index",
        "episode_index", "index", "task_index")
CAMERAS = ("rgb", "depth", "mask")


def view_columns(image: str) -> dict[str, str]:
    """Source column -> view column."""
    if image not in CAMERAS:
        raise ValueError(f"view image={image!r}: choose one of {CAMERAS}")
    return {f"observation.images.{image}": IMAGE, NC: STATE, **{k: k for k in KEPT}}


def view_state(nc, step) -> np.ndarray:
    """The view's state vector(s) [NC, step / 20] (from numpy arrays or floats)."""
    return np.stack([np.asarray(nc, np.float32), np.asarray(step, np.float32) / CLOCK_STEPS], -1)


def write_view(src: str | Path, out: str | Path, image: str = "rgb") -> Path:
    """Write the view of the dataset at `src` with camera `image` into the new folder `out`; returns `out`.
    A dataset without that camera or without the NC column is refused, and `out` must not exist. Writers
    racing for the same `out` (two trainings started at once) each build their own temporary folder; the
    first rename wins and the others, byte-identical, are discarded."""
    src, out = Path(src), Path(out)
    columns = view_columns(image)
    info = load_info(src)
    missing = sorted(set(columns) - set(info.features))
    if missing:
        raise ValueError(f"{src} cannot give an {image!r} view: it has no {', '.join(missing)}")
    if out.exists():
        raise FileExistsError(f"{out} exists: a view is written into a new folder")
    tmp = out.with_name(f"{out.name}.partial-{os.getpid()}-{threading.get_ident()}")
    shutil.rmtree(tmp, ignore_errors=True)
    for file in sorted((src / "data").glob("chunk-*/file-*.parquet")):
        target = tmp / file.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        _write_view_table(file, target, columns)
    for file in sorted((src / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        target = tmp / file.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        table = pq.read_table(file)
        pq.write_table(table.rename_columns([n.replace(f"stats/{NC}/", f"stats/{STATE}/") for n in table.column_names]),
                       target)
    shutil.copy2(src / "meta" / "tasks.parquet", tmp / "meta" / "tasks.parquet")
    info.features = {columns[k]: v for k, v in info.features.items() if k in columns}
    info.features[STATE] = {"dtype": "float32", "shape": [2], "names": STATE_NAMES}
    write_info(info, tmp)
    source_stats = load_stats(src)
    stats = {columns[k]: v for k, v in source_stats.items() if k in columns}
    stats[STATE] = _state_stats(stats[STATE], source_stats["frame_index"])
    write_stats(stats, tmp)
    meta = src / "meta" / "clothflat.json"
    if meta.exists():
        (tmp / "meta" / "clothflat.json").write_text(json.dumps(
            {**read_json(meta), "view": {"of": str(src), "image": image, "state": STATE_NAMES}}, indent=2))
    try:
        tmp.rename(out)
    except OSError:
        if not (out / "meta" / "info.json").exists():
            raise
        shutil.rmtree(tmp)  # another writer finished the same view first
    return out


def _state_stats(nc: dict, frame: dict) -> dict:
    """Stats of [NC, step / 20] from those of NC and of the frame index (each statistic per dimension)."""
    return {name: value if name == "count" else [float(value[0]), float(frame[name][0]) / CLOCK_STEPS]
            for name, value in nc.items() if name in frame}


def _write_view_table(src: Path, target: Path, columns: dict[str, str]) -> None:
    """One data file: kept columns renamed, NC replaced by the state vector, one row group per episode
    as in the source, the datasets library's feature metadata renamed to match."""
    parquet = pq.ParquetFile(src)
    metadata = json.loads(parquet.schema_arrow.metadata[HF_METADATA])
    features = metadata["info"]["features"]
    metadata["info"]["features"] = {columns[k]: v for k, v in features.items() if k in columns}
    metadata["info"]["features"][STATE] = {"feature": {"dtype": "float32", "_type": "Value"}, "length": 2,
                                           "_type": "List"}
    writer = None
    for group in range(parquet.num_row_groups):
        table = parquet.read_row_group(group, columns=list(columns))
        vectors = view_state(table[NC].to_numpy(), table["frame_index"].to_numpy())
        state = pa.FixedSizeListArray.from_arrays(pa.array(vectors.reshape(-1), pa.float32()), 2)
        table = table.set_column(table.column_names.index(NC), NC, state).rename_columns(
            [columns[n] for n in table.column_names])
        table = table.replace_schema_metadata({HF_METADATA: json.dumps(metadata).encode()})
        if writer is None:
            writer = pq.ParquetWriter(target, table.schema)
        writer.write_table(table)
    if writer is not None:
        writer.close()
