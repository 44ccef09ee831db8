"""Carry wheels to the GPU machine in less space: a wheel is a zip (deflate), and its files compress about
a third better under xz (PyAV's 40 MB wheel holds 118 MB of libraries: 28 MB as xz).

    python scripts/wheel_pack.py pack .whl .whlpack      # .whlpack/wheels.tar.xz: every wheel's files
    python scripts/wheel_pack.py unpack .whlpack/wheels.tar.xz DIR   # DIR/*.whl again, for pip --no-index

`unpack` rebuilds each wheel as a zip with the same file names and bytes (so its RECORD hashes hold and
pip installs it as it would the download). Standard library only: it runs on the GPU machine's Python.
"""

from __future__ import annotations

import argparse
import io
import tarfile
import zipfile
from pathlib import Path

ARCHIVE = "wheels.tar.xz"


def pack(wheels_dir: Path, out_dir: Path) -> Path:
    """Write out_dir/wheels.tar.xz holding each wheel's files under `<wheel file name>/`."""
    wheels = sorted(wheels_dir.glob("*.whl"))
    if not wheels:
        raise SystemExit(f"no .whl files in {wheels_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    archive = out_dir / ARCHIVE
    partial = archive.with_suffix(".partial")
    with tarfile.open(partial, "w:xz", preset=6) as tar:
        for wheel in wheels:
            with zipfile.ZipFile(wheel) as z:
                for info in z.infolist():
                    if info.is_dir():
                        continue
                    data = z.read(info)
                    member = tarfile.TarInfo(f"{wheel.name}/{info.filename}")
                    member.size, member.mode = len(data), (info.external_attr >> 16) & 0o777 or 0o644
                    tar.addfile(member, io.BytesIO(data))
    partial.replace(archive)  # a packing cut short leaves no archive that looks whole
    return archive


def unpack(archive: Path, out_dir: Path) -> list[Path]:
    """Rebuild the packed wheels as out_dir/*.whl; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    writers: dict[str, zipfile.ZipFile] = {}
    with tarfile.open(archive, "r:xz") as tar:
        for member in tar:
            wheel, _, name = member.name.partition("/")
            if not wheel.endswith(".whl") or not name or "/" in wheel or ".." in Path(name).parts:
                raise SystemExit(f"{archive}: unexpected member {member.name!r}")
            if wheel not in writers:
                writers[wheel] = zipfile.ZipFile(out_dir / wheel, "w", zipfile.ZIP_DEFLATED, compresslevel=1)
            info = zipfile.ZipInfo(name)
            info.external_attr, info.compress_type = (member.mode & 0o777) << 16, zipfile.ZIP_DEFLATED
            writers[wheel].writestr(info, tar.extractfile(member).read())
    for writer in writers.values():
        writer.close()
    return sorted(out_dir / name for name in writers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("pack")
    p.add_argument("wheels_dir", type=Path)
    p.add_argument("out_dir", type=Path)
    u = sub.add_parser("unpack")
    u.add_argument("archive", type=Path)
    u.add_argument("out_dir", type=Path)
    args = parser.parse_args()
    if args.command == "pack":
        archive = pack(args.wheels_dir, args.out_dir)
        print(f"{archive}: {archive.stat().st_size} bytes")
    else:
        wheels = unpack(args.archive, args.out_dir)
        print(f"{len(wheels)} wheels in {args.out_dir}")


if __name__ == "__main__":
    main()
