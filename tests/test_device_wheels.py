"""The GPU machine's wheel list (scripts/device_wheels.txt) against clothflat's installed requirements.

The GPU machine has no network: whatever clothflat needs beyond its preinstalled Python travels as wheels
(scripts/device_wheels.sh). These tests keep that list from rotting: every runtime requirement of clothflat,
followed recursively through the installed distributions' metadata (no network), must be preinstalled
there (a `device` line or one of their own requirements), carried at the installed version, or skipped
with a reason; and no line may name something nothing requires any more.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import subprocess
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]
LIST = ROOT / "scripts" / "device_wheels.txt"
SCRIPT = ROOT / "scripts" / "device_wheels.sh"
KINDS = ("device", "carry", "skip", "gl")  # gl: a Debian package of GL loaders, not a wheel
# the GPU machine: CPython 3.12 on x86-64 Linux
TARGET = default_environment() | {"python_version": "3.12", "python_full_version": "3.12.3", "sys_platform": "linux",
                                  "platform_system": "Linux", "platform_machine": "x86_64", "os_name": "posix",
                                  "implementation_name": "cpython", "platform_python_implementation": "CPython"}


def norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse(text: str) -> dict[str, dict[str, str | None]]:
    """{kind: {normalised name: pinned version or None}} from the list's lines."""
    entries: dict[str, dict[str, str | None]] = {k: {} for k in KINDS}
    seen: set[str] = set()
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        kind, spec, *reason = line.split()
        assert kind in KINDS, f"line {number}: unknown kind {kind!r}"
        name, _, version = spec.partition("==")
        assert norm(name) not in seen, f"line {number}: {name} is listed twice"
        seen.add(norm(name))
        if kind == "carry":
            assert version, f"line {number}: carry needs NAME==VERSION"
        if kind in ("skip", "gl"):
            assert reason, f"line {number}: {kind} needs a reason"
        entries[kind][norm(name)] = version or None
    return entries


def requirements(name: str, extras: frozenset[str]) -> list[tuple[str, frozenset[str]]]:
    """The installed distribution's runtime requirements on the target, with the extras asked of it."""
    found = []
    for line in md.requires(name) or []:
        req = Requirement(line)
        if req.marker is None or any(req.marker.evaluate(TARGET | {"extra": e}) for e in extras | {""}):
            found.append((norm(req.name), frozenset(req.extras)))
    return found


def closure(roots: list[tuple[str, frozenset[str]]], stop: set[str]) -> tuple[set[str], set[str]]:
    """Names reachable from roots, not descending into `stop`; and those reached that are not installed."""
    extras: dict[str, frozenset[str]] = {}
    missing: set[str] = set()
    todo = list(roots)
    while todo:
        name, want = todo.pop()
        have = extras.get(name)
        if have is not None and want <= have:
            continue
        extras[name] = (have or frozenset()) | want
        if name in stop:
            continue
        try:
            todo += requirements(name, extras[name])
        except md.PackageNotFoundError:
            missing.add(name)
    return set(extras), missing


@pytest.fixture(scope="module")
def entries() -> dict[str, dict[str, str | None]]:
    return parse(LIST.read_text())


@pytest.fixture(scope="module")
def clothflat_roots() -> list[tuple[str, frozenset[str]]]:
    try:
        return requirements("clothflat", frozenset())
    except md.PackageNotFoundError:
        pytest.skip("clothflat is not installed as a distribution (pip install -e .)")


@pytest.fixture(scope="module")
def preinstalled(entries) -> set[str]:
    """The GPU machine's packages: the device lines and, recursively, what they require."""
    names, _ = closure([(n, frozenset()) for n in entries["device"]], set())
    return names


def test_every_requirement_is_on_the_machine_or_listed(entries, clothflat_roots, preinstalled):
    covered = preinstalled | set(entries["carry"]) | set(entries["skip"])
    needed, missing = closure(clothflat_roots, stop=preinstalled | set(entries["skip"]))
    assert not missing, f"required but not installed here, so unchecked: {sorted(missing)}"
    unlisted = sorted(needed - covered)
    assert not unlisted, (f"clothflat now needs {unlisted} on the GPU machine: add carry NAME==VERSION (or skip "
                          f"NAME WHY) lines to {LIST.relative_to(ROOT)}")


def test_carried_versions_are_the_installed_ones(entries):
    wrong = {}
    for name, version in {**entries["carry"], **{n: v for n, v in entries["device"].items() if v}}.items():
        try:
            installed = md.version(name)
        except md.PackageNotFoundError:
            installed = None
        if installed != version:
            wrong[name] = (version, installed)
    assert not wrong, f"listed vs installed versions differ (update {LIST.relative_to(ROOT)}): {wrong}"


def test_no_stale_lines(entries, clothflat_roots, preinstalled):
    reachable, _ = closure(clothflat_roots, stop=preinstalled)
    listed = set(entries["carry"]) | set(entries["skip"])
    stale = sorted(listed - reachable)
    assert not stale, f"nothing requires {stale} any more: drop them from {LIST.relative_to(ROOT)}"
    overlap = sorted(listed & preinstalled)
    assert not overlap, f"{overlap} are already on the GPU machine (a device package requires them)"


def test_script_downloads_the_listed_wheels(entries):
    def listed(*flags: str) -> list[str]:
        done = subprocess.run(["bash", str(SCRIPT), "--print", *flags], capture_output=True, text=True, check=True)
        return done.stdout.split()

    carry = [f"{n}=={v}" for n, v in entries["carry"].items()]
    assert [norm(s) for s in listed()] == [norm(s) for s in carry]
