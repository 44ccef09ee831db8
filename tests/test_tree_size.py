"""The GPU machine's device call carries 64 MiB at most: the working tree (tracked files and untracked ones git
does not ignore), the packed wheels and the GL loaders. The tree stays within TREE_BUDGET, so that all three
leave at least HEADROOM under the limit (docs/gpu.md, "What travels")."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MIB = 2**20
LIMIT = 64 * MIB
HEADROOM = 4 * MIB
WHEEL_PACK = 37_211_536  # .whlpack/wheels.tar.xz, the 21 wheels of scripts/device_wheels.txt (docs/gpu.md)
GL_LOADERS = 255_776  # .gl/*.deb, its six GL loader packages
TREE_BUDGET = 24 * MIB  # at most LIMIT - HEADROOM - WHEEL_PACK - GL_LOADERS (24.27 MiB)


def travelling_files() -> list[Path]:
    """The files of the working tree that travel: tracked or untracked, not ignored, present, no links."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, check=True).stdout.decode().split("\0")
    return [p for p in sorted({ROOT / name for name in listed if name}) if p.is_file() and not p.is_symlink()]


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_tree_stays_within_its_budget():
    assert TREE_BUDGET + WHEEL_PACK + GL_LOADERS <= LIMIT - HEADROOM
    sizes = {p: p.stat().st_size for p in travelling_files()}
    total = sum(sizes.values())
    largest = sorted(sizes, key=sizes.get, reverse=True)[:5]
    assert total <= TREE_BUDGET, (f"the tree is {total / MIB:.2f} MiB, over its {TREE_BUDGET / MIB:.0f} MiB; largest: "
                                  + ", ".join(f"{p.relative_to(ROOT)} {sizes[p] / MIB:.1f} MiB" for p in largest))


@pytest.mark.skipif(not (ROOT / ".whlpack" / "wheels.tar.xz").is_file(), reason="no packed wheels here")
def test_packed_wheels_and_loaders_are_no_bigger_than_budgeted():
    assert (ROOT / ".whlpack" / "wheels.tar.xz").stat().st_size <= WHEEL_PACK
    assert sum(p.stat().st_size for p in (ROOT / ".gl").glob("*.deb")) <= GL_LOADERS
