"""The README's "A five-minute tour" runs as written: its Python block, and every command of its bash block in
order, in a temporary folder (where datasets/generated/tiny and outputs/ land; policies/ links to the
repository's), each path a command names with --out, --save or --output_dir there after it. The tour is tiny
already (the `tiny` recipe: 24 episodes of 10 steps), so it is not marked slow: CI runs it whole (about 5 minutes
on 2 busy cores, most of it generate, view crumple and dataset push)."""

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WRITES = re.compile(r"--(?:out|save|output_dir)[= ](\S+)")


def tour_block(language: str) -> str:
    """The first fenced `language` block of the README's tour section."""
    section = (ROOT / "README.md").read_text().split("\n## A five-minute tour\n", 1)[1].split("\n## ", 1)[0]
    return re.search(rf"^```{language}\n(.*?)^```", section, re.S | re.M).group(1)


def tour_commands() -> list[str]:
    """The bash block's commands, one a line once continued lines are joined."""
    return [line for line in tour_block("bash").replace("\\\n", " ").splitlines() if line.strip()]


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """`args` in `cwd`, with this Python's `clothflat` first on PATH."""
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)


def test_tour_python_block_runs(tmp_path):
    done = run([sys.executable, "-c", tour_block("python")], tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert 0 <= float(done.stdout.split()[-1]) <= 1.05  # the NC it prints


def test_tour_commands_run_in_order(tmp_path):
    commands = tour_commands()
    assert commands and all(c.startswith("clothflat ") for c in commands), commands
    (tmp_path / "policies").symlink_to(ROOT / "policies")
    for command in commands:
        done = run(["bash", "-c", command], tmp_path)
        assert done.returncode == 0, f"`{command}` exited {done.returncode}:\n{(done.stdout + done.stderr)[-3000:]}"
        missing = [path for path in WRITES.findall(command) if not (tmp_path / path).exists()]
        assert not missing, f"`{command}` wrote no {missing}"
