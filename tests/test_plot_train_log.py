"""scripts/plot_train_log.py: curves read from train_log.jsonl, summarised and plotted; bad logs and keys named."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "plot_train_log.py"


def write_log(folder: Path, qs: list[float]) -> Path:
    folder.mkdir(parents=True)
    lines = [json.dumps({"step": 50 * (i + 1), "q": q, "critic": 0.1 * i}) for i, q in enumerate(qs)]
    lines.append(json.dumps({"step": 50 * len(qs), "stopped": "time budget 60 s"}))
    (folder / "train_log.jsonl").write_text("\n".join(lines) + "\n")
    return folder


def plot(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)


def test_summary_rows_and_png(tmp_path):
    a = write_log(tmp_path / "drq", [-0.5, 0.25, 3.0, 40.0])
    b = write_log(tmp_path / "curl", [0.1, -2.0, 7.5])
    out = tmp_path / "curves"
    done = plot(str(a), str(b), "--keys", "q", "critic", "--out", str(out), "--symlog")
    assert done.returncode == 0, done.stderr
    rows = {tuple(cell.strip() for cell in line.split("|")[1:3]): [c.strip() for c in line.split("|")[3:8]]
            for line in done.stdout.splitlines() if line.startswith("| ") and "---" not in line}
    assert rows[("drq", "q")] == ["4", "-0.5", "40", "-0.5", "40"]
    assert rows[("curl", "q")] == ["3", "0.1", "7.5", "-2", "7.5"]
    assert rows[("curl", "critic")] == ["3", "0", "0.2", "0", "0.2"]
    png = out.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    named = tmp_path / "named.png"  # a path that already ends in .png is written as given
    assert plot(str(a), "--keys", "q", "--out", str(named)).returncode == 0
    assert named.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not (tmp_path / "named.png.png").exists()
    nested = tmp_path / "not" / "yet" / "there.png"  # a missing output folder is made
    assert plot(str(a), "--keys", "q", "--out", str(nested)).returncode == 0
    assert nested.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    folder = tmp_path / "plots"  # an existing folder gets train_log.png inside it, not a sibling plots.png
    folder.mkdir()
    assert plot(str(a), "--keys", "q", "--out", str(folder)).returncode == 0
    assert (folder / "train_log.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not (tmp_path / "plots.png").exists()


def test_unknown_key_and_bad_line_are_named(tmp_path):
    run = write_log(tmp_path / "run", [0.0, 1.0])
    done = plot(str(run), "--keys", "qq", "--out", str(tmp_path / "x"))
    assert done.returncode != 0 and "'qq'" in done.stderr and "critic, q, stopped" in done.stderr
    with (run / "train_log.jsonl").open("a") as log:
        log.write('{"step": 150, "q": \n')
    done = plot(str(run), "--keys", "q", "--out", str(tmp_path / "x"))
    assert done.returncode != 0 and "line 4 is not JSON" in done.stderr
    done = plot(str(tmp_path / "missing"), "--out", str(tmp_path / "x"))
    assert done.returncode != 0 and "no training log at" in done.stderr
    assert not (tmp_path / "x.png").exists()
