"""`clothflat dataset check`: counts and proportions against the recipe, LeRobot's metadata against the
data, every frame of every image key decoded, every numeric column checked against its feature in
`meta/info.json`, and a stock LeRobot load. A problem in a frame is named `file: episode E, frame F, key`."""

from __future__ import annotations

import io
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from PIL import Image, UnidentifiedImageError
from tqdm import tqdm

from clothflat.data.lerobot_io import CLOTHFLAT_META, UnreadableDataset, open_local_dataset, read_episode_table
from clothflat.data.recipe import parse_recipe
from clothflat.jsonfiles import read_json

RANGES = {"action": (-1.0, 1.0), "observation.nc": (0.0, 1.0)}  # closed intervals of a feature's values
EPISODE_COLUMNS = ("episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                   "dataset_to_index")
VIDEO_COLUMNS = ("chunk_index", "file_index", "from_timestamp")  # of `videos/<key>/...` in meta/episodes


def check_dataset(root: str | Path, progress: bool = False) -> dict:
    """Inspect a clothflat dataset; returns a report with a list of `problems` (empty when healthy)."""
    root = Path(root)
    meta_path = root / CLOTHFLAT_META
    if not meta_path.exists():
        raise FileNotFoundError(f"{root} is not a finished clothflat dataset (no {CLOTHFLAT_META})")
    meta = read_json(meta_path)
    info = read_json(root / "meta" / "info.json")
    recipe = parse_recipe(meta["recipe"])
    episodes = read_episode_table(root)
    problems = plan_problems(info, episodes, recipe, meta.get("augmentation", {}).get("copies", 1))
    records, found = episode_records(root, info)
    problems += found + total_problems(info, records)
    problems += data_problems(root, info, records, progress)
    problems += video_problems(root, info, records)
    loaded, stock = stock_load(root, recipe.name)
    actual = Counter(r["policy"] for r in episodes)
    fractions = {k: v / max(len(episodes), 1) for k, v in sorted(actual.items())}
    return {"root": str(root), "version": meta["version"], "episodes": len(episodes),
            "frames": info["total_frames"], "policy_fractions": fractions, "stock_load": loaded,
            "problems": problems + stock}


def plan_problems(info: dict, episodes: list[dict], recipe, copies: int) -> list[str]:
    """Episode and frame counts and policy counts against the recipe (`copies` of each in an up-sampled version)."""
    problems = []
    expected_episodes = recipe.episodes * copies
    expected_frames = expected_episodes * (recipe.steps + 1)
    if info["total_episodes"] != expected_episodes or len(episodes) != expected_episodes:
        problems.append(f"{info['total_episodes']} episodes in info.json, {len(episodes)} records, "
                        f"recipe plans {expected_episodes}")
    if info["total_frames"] != expected_frames:
        problems.append(f"{info['total_frames']} frames, expected {expected_frames}")
    planned = Counter({name: n * copies for name, n in Counter(spec.policy for spec in recipe.plan()).items()})
    actual = Counter(r["policy"] for r in episodes)
    if planned != actual:
        diff = {k: (actual.get(k, 0), planned.get(k, 0)) for k in planned | actual if actual[k] != planned[k]}
        problems.append(f"policy counts differ from the recipe's plan (actual, planned): {diff}")
    return problems


def episode_records(root: Path, info: dict) -> tuple[list[dict], list[str]]:
    """LeRobot's per-episode records (meta/episodes/*.parquet, without stats), and what kept any from being read."""
    needed = list(EPISODE_COLUMNS) + [f"videos/{key}/{name}" for key, feature in info["features"].items()
                                      if feature["dtype"] == "video" for name in VIDEO_COLUMNS]
    records, problems = [], []
    for path in sorted((root / "meta" / "episodes").rglob("*.parquet")):
        rel = path.relative_to(root).as_posix()
        try:
            records += pq.read_table(path, columns=needed).to_pylist()
        except Exception as err:  # noqa: BLE001 - a damaged file is a finding, not a crash
            problems.append(f"{rel}: cannot be read ({_error(err)})")
    return sorted(records, key=lambda r: r["episode_index"]), problems


def total_problems(info: dict, records: list[dict]) -> list[str]:
    """meta/info.json's totals against meta/episodes."""
    problems = []
    indices = [r["episode_index"] for r in records]
    if indices != list(range(len(records))):
        problems.append(f"meta/episodes: episode indices {_spans(indices)}, not 0 to {len(records) - 1} once each")
    if len(records) != info["total_episodes"]:
        problems.append(f"meta/info.json: total_episodes {info['total_episodes']}, "
                        f"meta/episodes lists {len(records)} episodes")
    lengths = sum(r["length"] for r in records)
    if lengths != info["total_frames"]:
        problems.append(f"meta/info.json: total_frames {info['total_frames']}, meta/episodes' lengths sum to {lengths}")
    return problems


def data_problems(root: Path, info: dict, records: list[dict], progress: bool = False) -> list[str]:
    """Every data file against meta/episodes (which episodes, how many frames) and every frame against the features."""
    expected: dict[str, dict[int, int]] = defaultdict(dict)  # data file -> {episode: length}
    for r in records:
        expected[data_file(info, r)][r["episode_index"]] = r["length"]
    present = {p.relative_to(root).as_posix() for p in (root / "data").rglob("*.parquet")}
    problems = [f"{rel}: missing (meta/episodes stores episodes {_spans(episodes)} there)"
                for rel, episodes in sorted(expected.items()) if rel not in present]
    rows = 0
    for rel in tqdm(sorted(present), desc="checking data files", unit="file", disable=not progress):
        table, found = read_data_file(root / rel, rel)
        problems += found
        if table is not None:
            problems += length_problems(rel, table, expected.get(rel, {}))
            problems += table_problems(rel, table, info["features"])
            rows += table.num_rows
    if rows != info["total_frames"]:
        problems.append(f"data/: {rows} readable frames, meta/info.json says {info['total_frames']}")
    return problems


def data_file(info: dict, record: dict) -> str:
    """The data file (relative path) that meta/episodes stores an episode in."""
    return info["data_path"].format(chunk_index=record["data/chunk_index"], file_index=record["data/file_index"])


def read_data_file(path: Path, rel: str) -> tuple[pa.Table | None, list[str]]:
    """A data file's readable row groups as one table (None if none can be read), and the unreadable ones."""
    try:
        parquet = pq.ParquetFile(path)
    except Exception as err:  # noqa: BLE001 - pyarrow raises OSError, ArrowInvalid, ...
        return None, [f"{rel}: cannot be read ({_error(err)})"]
    tables, problems = [], []
    for group in range(parquet.num_row_groups):
        try:
            tables.append(parquet.read_row_group(group))
        except Exception as err:  # noqa: BLE001
            problems.append(f"{rel}: row group {group} cannot be read ({_error(err)})")
    return (pa.concat_tables(tables) if tables else None), problems


def length_problems(rel: str, table: pa.Table, lengths: dict[int, int]) -> list[str]:
    """Episodes of a data file whose frame count differs from meta/episodes' `lengths`, or that it does not list."""
    if "episode_index" not in table.column_names:
        return []  # table_problems names the missing column
    counts = Counter(table.column("episode_index").to_pylist())
    problems = [f"{rel}: episode {e} has {counts.get(e, 0)} frames, meta/episodes says {n}"
                for e, n in sorted(lengths.items()) if counts.get(e, 0) != n]
    problems += [f"{rel}: holds {n} frames of episode {e}, which meta/episodes does not store there"
                 for e, n in sorted(counts.items()) if e not in lengths]
    return problems


class Rows:
    """Names a data table's rows `file: episode E, frame F, key` (by row number if those columns are unusable)."""

    def __init__(self, rel: str, table: pa.Table):
        self.rel = rel
        self.episode, self.frame = (_int_column(table, name) for name in ("episode_index", "frame_index"))

    def name(self, row: int, key: str) -> str:
        if self.episode is None or self.frame is None:
            return f"{self.rel}: row {row}, {key}"
        return f"{self.rel}: episode {self.episode[row]}, frame {self.frame[row]}, {key}"


def table_problems(rel: str, table: pa.Table, features: dict) -> list[str]:
    """Every frame of a data table against the features: images decoded, numeric values checked."""
    rows = Rows(rel, table)
    problems = []
    for key, feature in features.items():
        if feature["dtype"] in ("video", "string"):  # videos: video_problems; a string has no range
            continue
        if key not in table.column_names:
            problems.append(f"{rel}: no column {key}")
            continue
        check = image_problems if feature["dtype"] == "image" else value_problems
        problems += check(table.column(key).combine_chunks(), key, feature, rows)
    return problems


def image_problems(column: pa.Array, key: str, feature: dict, rows: Rows) -> list[str]:
    """Each frame whose image is missing, does not decode, or is not of the feature's shape."""
    if not pa.types.is_struct(column.type) or column.type.get_field_index("bytes") < 0:
        return [f"{rows.rel}: {key} is stored as {column.type}, not as image bytes"]
    images = [None if value is None else value["bytes"] for value in column.to_pylist()]
    return [f"{rows.name(row, key)}: {why}" for row, data in enumerate(images)
            if (why := image_problem(data, tuple(feature["shape"])))]


def image_problem(data: bytes | None, shape: tuple) -> str | None:
    """What keeps `data` from being an image of `shape` (height, width, channels), or None."""
    if not data:
        return "no image bytes"
    try:
        with Image.open(io.BytesIO(data)) as image:
            image.load()
            size = (image.height, image.width, len(image.getbands()))
    except UnidentifiedImageError:
        return f"{len(data)} bytes that are no image"
    except Exception as err:  # noqa: BLE001 - PIL raises OSError, ValueError, SyntaxError, ...
        return f"image does not decode ({_error(err)})"
    return None if size == shape else f"a {_shape(size)} image, its feature's shape is {_shape(shape)}"


def value_problems(column: pa.Array, key: str, feature: dict, rows: Rows) -> list[str]:
    """Frames whose value of a numeric column is missing, of another shape, not finite or out of RANGES;
    a column of another dtype than its feature's is one problem."""
    dtype, shape = np.dtype(feature["dtype"]), tuple(feature["shape"])
    listed = pa.types.is_list(column.type) or pa.types.is_fixed_size_list(column.type)
    flat = pc.list_flatten(column) if listed else column
    if _numpy_dtype(flat.type) != dtype:
        return [f"{rows.rel}: {key} is stored as {flat.type}, its feature's dtype is {dtype}"]
    parent = pc.list_parent_indices(column).to_numpy() if listed else np.arange(len(column))
    count = np.bincount(parent, minlength=len(column))
    missing = column.is_null().to_numpy(zero_copy_only=False)
    missing[parent[flat.is_null().to_numpy(zero_copy_only=False)]] = True
    size = int(np.prod(shape))
    wrong = np.flatnonzero(missing | (count != size))
    if len(wrong):
        return [f"{rows.name(r, key)}: {'a missing value' if missing[r] else f'{count[r]} values'}, "
                f"its feature's shape is {shape}" for r in wrong]
    values = flat.to_numpy(zero_copy_only=False).reshape(len(column), size)
    finite = np.isfinite(values).all(1) if dtype.kind == "f" else np.ones(len(column), bool)
    problems = [f"{rows.name(r, key)}: {_values(values[r])} is not finite" for r in np.flatnonzero(~finite)]
    if key in RANGES:
        low, high = RANGES[key]
        outside = finite & ((values < low) | (values > high)).any(1)
        problems += [f"{rows.name(r, key)}: {_values(values[r])} outside [{low:g}, {high:g}]"
                     for r in np.flatnonzero(outside)]
    return problems


def video_problems(root: Path, info: dict, records: list[dict]) -> list[str]:
    """Every video file decoded frame by frame, and each episode's frames looked up at their timestamps."""
    problems = []
    for key, feature in info["features"].items():
        if feature["dtype"] != "video":
            continue
        by_file = defaultdict(list)
        for r in records:
            by_file[info["video_path"].format(video_key=key, chunk_index=r[f"videos/{key}/chunk_index"],
                                              file_index=r[f"videos/{key}/file_index"])].append(r)
        for rel, episodes in sorted(by_file.items()):
            problems += video_file_problems(root / rel, rel, key, tuple(feature["shape"][:2]), episodes, info["fps"])
    return problems


def video_file_problems(path: Path, rel: str, key: str, size: tuple, episodes: list[dict], fps: float) -> list[str]:
    """One video file's frames against the `episodes` stored in it: each there, each of `size` (height, width)."""
    if not path.is_file():
        return [f"{rel}: missing (meta/episodes stores episodes {_spans([r['episode_index'] for r in episodes])} "
                "there)"]
    frames, error = decode_video(path)
    problems = [f"{rel}: decoding stops after {len(frames)} frames ({error})"] if error else []
    for r in episodes:
        start = r[f"videos/{key}/from_timestamp"]
        found = {round((time - start) * fps): shape for time, shape in frames}
        for frame in range(r["length"]):
            where = f"{rel}: episode {r['episode_index']}, frame {frame}, {key}"
            if frame not in found:
                problems.append(f"{where}: not in the video")
            elif found[frame] != size:
                problems.append(f"{where}: a {_shape(found[frame])} frame, its feature's shape is {_shape(size)}")
    return problems


def decode_video(path: Path) -> tuple[list[tuple[float, tuple[int, int]]], str | None]:
    """Each decoded frame's time and (height, width), and the error that stopped decoding, if any."""
    import av  # only video storage needs it

    frames = []
    try:
        with av.open(str(path)) as container:
            for frame in container.decode(video=0):
                frames.append((float(frame.time), (frame.height, frame.width)))
    except Exception as err:  # noqa: BLE001 - pyav raises its own errors per FFmpeg failure
        return frames, _error(err)
    return frames, None


def frame_problems(root: str | Path, index: int) -> list[str]:
    """What is wrong with the frame at position `index` of a dataset, named as `check_dataset` names it."""
    root = Path(root)
    info = read_json(root / "meta" / "info.json")
    records, problems = episode_records(root, info)
    record = next((r for r in records if r["dataset_from_index"] <= index < r["dataset_to_index"]), None)
    if record is None:
        return problems + [f"meta/episodes: no episode holds frame {index}"]
    rel = data_file(info, record)
    table, found = read_data_file(root / rel, rel)
    problems += found
    if table is not None and "index" in table.column_names:
        problems += table_problems(rel, table.filter(pc.equal(table.column("index"), index)), info["features"])
    return problems + video_problems(root, info, [record])


def damaged_frame(root: str | Path, index: int, err: Exception | None = None) -> ValueError:
    """The error for a frame that cannot be used: its file, episode, frame and key, as `dataset check` names them."""
    problems = frame_problems(root, index) or [f"frame {index}: {_error(err) if err else 'damaged'}"]
    more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
    return ValueError(f"dataset {root}: {problems[0]}{more}; `clothflat dataset check {root}` lists every problem")


def stock_load(root: Path, name: str) -> tuple[dict, list[str]]:
    """Frame count, episodes and keys as stock LeRobot loads them (its first and last frame), and its failures."""
    try:
        ds = open_local_dataset(root, name)
        first, last = ds[0], ds[len(ds) - 1]
    except Exception as err:  # noqa: BLE001 - any failure of the stock loader is a finding
        reason = err.reason if isinstance(err, UnreadableDataset) else _error(err)
        return {}, [f"stock LeRobotDataset failed to load: {reason}"]
    loaded = {"frames": len(ds), "episodes": ds.num_episodes, "keys": sorted(k for k in first if "." in k)}
    problems = [] if bool(last["observation.is_terminal"]) else ["the last frame is not a terminal observation"]
    return loaded, problems


def format_report(report: dict) -> str:
    """Human-readable lines of a check report."""
    lines = [f"{report['root']}: version {report['version']}, {report['episodes']} episodes, {report['frames']} frames"]
    lines += [f"  {name:<24s} {frac:.3f}" for name, frac in report["policy_fractions"].items()]
    lines.append(f"  stock LeRobot load: {report['stock_load'] or 'FAILED'}")
    problems = report["problems"]
    lines += [f"  PROBLEM: {p}" for p in problems]
    lines.append(f"  {len(problems)} problems" if problems else "  ok")
    return "\n".join(lines)


def _int_column(table: pa.Table, name: str) -> np.ndarray | None:
    if name not in table.column_names or not pa.types.is_integer(table.column(name).type) \
            or table.column(name).null_count:
        return None
    return table.column(name).to_numpy()


def _numpy_dtype(arrow_type: pa.DataType) -> np.dtype | None:
    try:
        return np.dtype(arrow_type.to_pandas_dtype())
    except (NotImplementedError, TypeError):
        return None


def _spans(indices: list[int]) -> str:
    """Sorted episode indices as ranges: '0-3, 5, 7-8'."""
    spans: list[list[int]] = []
    for i in sorted(indices):
        if spans and i == spans[-1][1] + 1:
            spans[-1][1] = i
        else:
            spans.append([i, i])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in spans)


def _values(values: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values.tolist()) + "]"


def _shape(shape: tuple) -> str:
    return "x".join(str(n) for n in shape)


def _error(err: Exception) -> str:
    return f"{type(err).__name__}: {err}"
