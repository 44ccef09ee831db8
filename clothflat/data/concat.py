"""Concatenate LeRobot v3 shards of one recipe into one dataset by copying encoded bytes.

LeRobot's `aggregate_datasets` decodes every data file into pandas (images through the `datasets`
library) and, while a destination file is under its size limit, re-reads and rewrites that whole file
for each shard appended to it: about 100 frames per second on this machine, and slower as the data grows.
Shards of one recipe share features, fps and tasks, so their parquet tables can be concatenated as they
are (PNG bytes untouched) with only the index columns shifted, and their video files copied whole (one
file per shard and key; episodes keep their timestamps inside it). The output is the layout stock
`LeRobotDataset` reads: data files of at most `data_files_size_in_mb` with one row group per episode,
the episodes table, tasks, info and stats.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from lerobot.datasets.compute_stats import aggregate_stats
from lerobot.datasets.io_utils import (
    load_info, load_stats, load_tasks, write_info, write_stats, write_table_one_row_group_per_episode, write_tasks,
)
from lerobot.datasets.utils import DEFAULT_DATA_PATH, DEFAULT_EPISODES_PATH, update_chunk_file_indices

HF_METADATA = b"huggingface"  # the datasets library's schema metadata: image features, and a random fingerprint
EPISODE_ROWS_PER_FILE = 50_000  # the episodes table of mix56k (56,100 rows, ~45 MB) in two files
SHIFTED_STATS = ("min", "max", "mean", "q01", "q10", "q50", "q90", "q99")  # per-episode stats that move with an offset


def concat_shards(shards: list[Path], out: Path) -> int:
    """Write the concatenation of `shards` (LeRobot v3 datasets of one recipe, in order) into the empty or
    new folder `out`; returns the number of frames. Shards that differ in features, fps or tasks are refused."""
    shards, out = [Path(s) for s in shards], Path(out)
    out.mkdir(parents=True, exist_ok=True)
    infos = [load_info(s) for s in shards]
    first = infos[0]
    tasks = load_tasks(shards[0])
    for shard, info in zip(shards[1:], infos[1:]):
        if info.features != first.features or info.fps != first.fps:
            raise ValueError(f"cannot concatenate {shard}: its features or fps differ from {shards[0]}")
        if not load_tasks(shard).equals(tasks):
            raise ValueError(f"cannot concatenate {shard}: its tasks differ from {shards[0]}")
    video_keys = [k for k, f in first.features.items() if f["dtype"] == "video"]
    writer = _DataWriter(out, first.data_files_size_in_mb, first.chunks_size)
    video_index = {key: (0, 0) for key in video_keys}
    rows, episodes, frames = [], 0, 0
    for shard in shards:
        table = _episode_table(shard)
        data_map = {}
        for chunk, file in sorted(set(zip(table["data/chunk_index"], table["data/file_index"]))):
            data = pq.read_table(shard / DEFAULT_DATA_PATH.format(chunk_index=chunk, file_index=file))
            data_map[(chunk, file)] = writer.add(_shifted(data, episodes, frames))
        _remap(table, "data/chunk_index", "data/file_index", data_map)
        for key in video_keys:
            video_index[key] = _copy_videos(shard, out, key, table, video_index[key], first)
        table = _shift_episode_table(table, episodes, frames)
        rows.append(table)
        episodes += int(table["length"].count())
        frames += int(table["length"].sum())
    writer.close()
    _write_episodes(pd.concat(rows, ignore_index=True), out)
    write_tasks(tasks, out)
    info = first
    info.total_episodes, info.total_frames, info.total_tasks = episodes, frames, len(tasks)
    info.splits = {"train": f"0:{episodes}"}
    write_info(info, out)
    write_stats(aggregate_stats([load_stats(s) for s in shards]), out)
    return frames


def _episode_table(root: Path) -> pd.DataFrame:
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def _shifted(data: pa.Table, episodes: int, frames: int) -> pa.Table:
    """A shard's data table with episode_index and index moved past the episodes and frames before it, and
    without the `datasets` library's random fingerprint in its schema (so equal shards give equal bytes)."""
    for name, offset in (("episode_index", episodes), ("index", frames)):
        column = data.schema.get_field_index(name)
        data = data.set_column(column, name, pc.add(data.column(name), pa.scalar(offset, pa.int64())))
    metadata = dict(data.schema.metadata or {})
    if HF_METADATA in metadata:
        hf = json.loads(metadata[HF_METADATA])
        hf.pop("fingerprint", None)
        metadata[HF_METADATA] = json.dumps(hf).encode()
    return data.replace_schema_metadata(metadata)


def _shift_episode_table(table: pd.DataFrame, episodes: int, frames: int) -> pd.DataFrame:
    table["episode_index"] += episodes
    table["dataset_from_index"] += frames
    table["dataset_to_index"] += frames
    for name, offset in (("episode_index", episodes), ("index", frames)):
        for stat in SHIFTED_STATS:
            column = f"stats/{name}/{stat}"
            if column in table.columns:
                table[column] = [np.asarray(v) + offset for v in table[column]]
    return table


def _copy_videos(shard: Path, out: Path, key: str, table: pd.DataFrame, next_index: tuple[int, int], info) -> tuple:
    """Copy the shard's video files of `key` whole under new chunk/file indices; returns the next free one."""
    chunk_col, file_col = f"videos/{key}/chunk_index", f"videos/{key}/file_index"
    mapping = {}
    for chunk, file in sorted(set(zip(table[chunk_col], table[file_col]))):
        src = shard / info.video_path.format(video_key=key, chunk_index=chunk, file_index=file)
        dst = out / info.video_path.format(video_key=key, chunk_index=next_index[0], file_index=next_index[1])
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        mapping[(chunk, file)] = next_index
        next_index = update_chunk_file_indices(*next_index, info.chunks_size)
    _remap(table, chunk_col, file_col, mapping)
    return next_index


def _remap(table: pd.DataFrame, chunk_col: str, file_col: str, mapping: dict) -> None:
    """Replace each row's (chunk, file) by mapping[(chunk, file)]."""
    pairs = np.array([mapping[(c, f)] for c, f in zip(table[chunk_col], table[file_col])], dtype=np.int64)
    table[chunk_col], table[file_col] = pairs[:, 0], pairs[:, 1]


def _write_episodes(table: pd.DataFrame, out: Path) -> None:
    for k, start in enumerate(range(0, len(table), EPISODE_ROWS_PER_FILE)):
        part = table.iloc[start:start + EPISODE_ROWS_PER_FILE].copy()
        part["meta/episodes/chunk_index"], part["meta/episodes/file_index"] = 0, k
        path = out / DEFAULT_EPISODES_PATH.format(chunk_index=0, file_index=k)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pandas(part, preserve_index=False), path)


class _DataWriter:
    """Data files of at most `max_mb` (as the shards' encoded sizes add up), one row group per episode."""

    def __init__(self, out: Path, max_mb: float, chunk_size: int):
        self.out, self.max_bytes, self.chunk_size = out, max_mb * 2**20, chunk_size
        self.index, self.pending, self.size = (0, 0), [], 0

    def add(self, table: pa.Table) -> tuple[int, int]:
        """Queue a table; returns the (chunk, file) it will be written to."""
        if self.pending and self.size + table.nbytes > self.max_bytes:
            self._flush()
        self.pending.append(table)
        self.size += table.nbytes
        return self.index

    def close(self) -> None:
        if self.pending:
            self._flush()

    def _flush(self) -> None:
        path = self.out / DEFAULT_DATA_PATH.format(chunk_index=self.index[0], file_index=self.index[1])
        path.parent.mkdir(parents=True, exist_ok=True)
        write_table_one_row_group_per_episode(pa.concat_tables(self.pending), path)
        self.index = update_chunk_file_indices(*self.index, self.chunk_size)
        self.pending, self.size = [], 0
