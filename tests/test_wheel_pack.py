"""scripts/wheel_pack.py: wheels packed as one xz archive come back as wheels pip installs, file for file."""

import base64
import hashlib
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "wheel_pack.py"


def _record_line(name: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{name},sha256={digest},{len(data)}"


def _make_wheel(folder: Path, name: str, value: int) -> Path:
    """A minimal pure-Python wheel holding module `name` with VALUE = value and a large compressible file."""
    files = {f"{name}/__init__.py": f"VALUE = {value}\n".encode(),
             f"{name}/table.txt": b"0123456789abcdef" * 20000,
             f"{name}-1.0.dist-info/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n".encode(),
             f"{name}-1.0.dist-info/WHEEL": b"Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n"}
    record = f"{name}-1.0.dist-info/RECORD"
    lines = [_record_line(k, v) for k, v in files.items()] + [f"{record},,"]
    files[record] = ("\n".join(lines) + "\n").encode()
    wheel = folder / f"{name}-1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in files.items():
            z.writestr(k, v)
    return wheel


def _run(*args) -> None:
    subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], check=True, capture_output=True, text=True)


def test_packed_wheels_come_back_file_for_file_and_install(tmp_path):
    src = tmp_path / "whl"
    src.mkdir()
    wheels = [_make_wheel(src, "alpha", 1), _make_wheel(src, "beta", 2)]
    _run("pack", src, tmp_path / "pack")
    archive = tmp_path / "pack" / "wheels.tar.xz"
    assert archive.stat().st_size < sum(w.stat().st_size for w in wheels)  # xz beats deflate here
    _run("unpack", archive, tmp_path / "back")
    for wheel in wheels:
        with zipfile.ZipFile(wheel) as a, zipfile.ZipFile(tmp_path / "back" / wheel.name) as b:
            assert {i.filename: a.read(i) for i in a.infolist()} == {i.filename: b.read(i) for i in b.infolist()}
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-index", "--no-deps", "--target", str(site),
                    *map(str, sorted((tmp_path / "back").glob("*.whl")))], check=True, capture_output=True)
    done = subprocess.run([sys.executable, "-c", "import alpha, beta; print(alpha.VALUE + beta.VALUE)"],
                          cwd=tmp_path, env={"PYTHONPATH": str(site)}, capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "3"


def test_unpack_refuses_a_member_outside_its_wheel(tmp_path):
    archive = tmp_path / "wheels.tar.xz"
    with tarfile.open(archive, "w:xz") as tar:
        evil = tmp_path / "evil"
        evil.write_bytes(b"x")
        tar.add(evil, arcname="a-1.0-py3-none-any.whl/../../evil")
    with pytest.raises(subprocess.CalledProcessError) as failed:
        _run("unpack", archive, tmp_path / "back")
    assert "unexpected member" in failed.value.stderr


def test_pack_of_an_empty_folder_is_refused_by_name(tmp_path):
    with pytest.raises(subprocess.CalledProcessError) as failed:
        _run("pack", tmp_path, tmp_path / "pack")
    assert f"no .whl files in {tmp_path}" in failed.value.stderr
