"""Versioned publishing: push and pull datasets to the Hugging Face Hub or to a mirror (a directory or
an s3:// URL) with a checksum manifest verified on pull.

Mirror layout: `<remote>/<repo_id>/v<X.Y.Z>/` holds the dataset's files and `manifest.json`
(sha256 and size of every file), written last, so a version without a manifest is not published.
A pulled manifest is untrusted: a path that is not plain names under the version's folder (`..`, an
absolute path, a hidden or odd name) is refused before anything is written, a link on a mirror is refused,
and every file is checked against its size and sha256 before the folder is moved into place.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from huggingface_hub import HfApi, hf_hub_download, snapshot_download
from huggingface_hub.errors import RemoteEntryNotFoundError

from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.data.recipe import SEMVER
from clothflat.jsonfiles import read_json
from clothflat.paths import out_folder

MANIFEST = "manifest.json"
REPO_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*")
PATH_PART = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")  # one name of a manifest path: never '', '.', '..'
SHA256 = re.compile(r"[0-9a-f]{64}")


class PublishError(RuntimeError):
    """A push or pull that must not go ahead (changed data under a published version, a bad checksum)."""


def normalise_version(version: str) -> str:
    """'v1.2.3' or '1.2.3' -> 'v1.2.3'; anything else is refused."""
    bare = version.removeprefix("v")
    if not SEMVER.match(bare):
        raise ValueError(f"version {version!r} is not semver vX.Y.Z")
    return f"v{bare}"


def build_manifest(root: str | Path) -> dict[str, dict]:
    """sha256 and size of every file under `root` (sorted relative paths; hidden entries skipped)."""
    root = Path(root)
    files = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if any(part.startswith(".") for part in rel.split("/")):
            continue
        digest = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        files[rel] = {"sha256": digest.hexdigest(), "size": path.stat().st_size}
    return files


def manifest_files(document, where: str) -> dict[str, dict]:
    """The `files` of a manifest document: each a relative path of plain names (letters, digits, '.', '_',
    '-'; no '..', no absolute path, no hidden name) with a sha256 and a size; else a PublishError naming it."""
    files = document.get("files") if isinstance(document, dict) else None
    if not isinstance(files, dict):
        raise PublishError(f"manifest of {where} holds no `files` mapping; refused")
    for rel, entry in files.items():
        if not all(PATH_PART.fullmatch(part) for part in rel.split("/")):
            raise PublishError(f"manifest of {where} lists {rel!r}: not a relative path of plain names (letters, "
                               "digits, '.', '_', '-'; no '..', absolute path or hidden name); refused")
        sha, size = (entry.get("sha256"), entry.get("size")) if isinstance(entry, dict) else (None, None)
        if not (isinstance(sha, str) and SHA256.fullmatch(sha) and type(size) is int and size >= 0):
            raise PublishError(f"manifest of {where}: {rel!r} has {entry!r}, not a sha256 and a size; refused")
    return files


def dataset_digest(root: str | Path) -> str:
    """One sha256 over the manifest: equal digests mean byte-identical datasets."""
    return hashlib.sha256(json.dumps(build_manifest(root), sort_keys=True).encode()).hexdigest()


def verify_manifest(root: Path, manifest: dict[str, dict]) -> None:
    """Raise PublishError naming the first missing, extra or altered file."""
    actual = build_manifest(root)
    for rel, entry in manifest.items():
        if rel not in actual:
            raise PublishError(f"{rel} is missing")
        if actual[rel]["size"] != entry["size"]:
            raise PublishError(f"{rel} is {actual[rel]['size']} bytes, its manifest says {entry['size']}")
        if actual[rel] != entry:
            raise PublishError(f"{rel} fails its checksum (expected sha256 {entry['sha256'][:12]})")
    extra = sorted(set(actual) - set(manifest))
    if extra:
        raise PublishError(f"{extra[0]} is not in the manifest")


def holds(root: Path, manifest: dict[str, dict]) -> bool:
    """Whether `root` holds exactly the manifest's files, byte for byte (names and sizes are compared first,
    so that a large unrelated folder is not read)."""
    found = list(itertools.islice((p for p in root.rglob("*") if p.is_file()), len(manifest) + 1))
    sizes = {p.relative_to(root).as_posix(): p.stat().st_size for p in found}
    if sizes != {rel: entry["size"] for rel, entry in manifest.items()}:
        return False
    return build_manifest(root) == manifest


def _dataset_version(root: Path) -> str:
    meta_path = root / CLOTHFLAT_META
    if not meta_path.exists():
        raise FileNotFoundError(f"{root} is not a finished clothflat dataset (no {CLOTHFLAT_META})")
    return normalise_version(read_json(meta_path)["version"])


def check_repo_id(repo_id: str) -> str:
    """`owner/name` as the Hub spells repositories (letters, digits, '-', '_', '.'), or a ValueError: a
    mirror stores a dataset under this path, so nothing else may reach outside it."""
    if not isinstance(repo_id, str) or not REPO_ID.fullmatch(repo_id) or ".." in repo_id:
        raise ValueError(f"repo id {repo_id!r} is not owner/name (letters, digits, '-', '_', '.')")
    return repo_id


def push(root: str | Path, repo_id: str, version: str, remote: str | None = None) -> str:
    """Publish the dataset at `root` as `repo_id` at `version`; returns where it went.

    A dataset that `clothflat dataset check` finds a problem in is refused, and so is different content
    under an existing version; the same content is a no-op.
    """
    from clothflat.data.check import check_dataset  # check imports LeRobot: only a push needs it

    root = Path(root)
    check_repo_id(repo_id)
    version = normalise_version(version)
    recorded = _dataset_version(root)
    if recorded != version:
        raise PublishError(f"dataset {root} records version {recorded}, not {version}")
    problems = check_dataset(root)["problems"]
    if problems:
        raise PublishError(f"dataset {root} is not published: {'; '.join(problems)}")
    manifest = manifest_files({"files": build_manifest(root)}, f"dataset {root}")  # what a pull would refuse
    if remote is None:
        return _hub_push(root, repo_id, version, manifest)
    mirror = open_mirror(remote)
    prefix = f"{repo_id}/{version}"
    published = mirror.read_manifest(prefix)
    if published is not None:
        if published == manifest:
            return f"{remote}/{prefix} (already published, identical)"
        raise PublishError(f"{repo_id} {version} is already published at {remote} with different content; "
                           "bump the version")
    mirror.upload(root, prefix, manifest)
    return f"{remote}/{prefix}"


def pull(repo_id: str, version: str, out: str | Path, remote: str | None = None) -> Path:
    """Fetch `repo_id` at `version` into `out`: its manifest is checked before anything is written, and every
    file against it before the staged folder becomes `out`; a failed pull leaves nothing behind, and a pull
    into a folder that holds the version already (a rerun) is a no-op."""
    out = Path(out)
    check_repo_id(repo_id)
    version = normalise_version(version)
    out_folder(out, "output folder")
    prefix = f"{repo_id}/{version}"
    mirror = None if remote is None else open_mirror(remote)
    manifest = _hub_manifest(repo_id, version) if mirror is None else mirror.read_manifest(prefix)
    if manifest is None:
        raise FileNotFoundError(f"{repo_id} {version} is not published at {remote}")
    if out.exists() and any(out.iterdir()):
        if not holds(out, manifest):
            raise ValueError(f"output folder {out} is not empty (and holds no copy of {repo_id} {version})")
        return out  # pulled already: a rerun of a pull killed after its folder was moved into place
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.pulling"  # same filesystem: the final move is a rename
    shutil.rmtree(staging, ignore_errors=True)  # what a pull killed while downloading left
    staging.mkdir()
    try:
        if mirror is None:
            _hub_download(repo_id, version, staging)
        else:
            mirror.download(prefix, manifest, staging)
        verify_manifest(staging, manifest)
        if out.exists():
            out.rmdir()
        os.replace(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


class DirectoryMirror:
    """A mirror on a (possibly network-mounted) directory."""

    def __init__(self, base: str):
        self.base = Path(base.removeprefix("file://"))

    def read_manifest(self, prefix: str) -> dict | None:
        path = self.base / prefix / MANIFEST
        return manifest_files(read_json(path), str(path)) if path.exists() else None

    def upload(self, root: Path, prefix: str, manifest: dict) -> None:
        target = self.base / prefix
        tmp = target.with_name(target.name + ".uploading")
        shutil.rmtree(tmp, ignore_errors=True)
        for rel in manifest:
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / rel, tmp / rel)
        (tmp / MANIFEST).write_text(json.dumps({"files": manifest}, indent=1, sort_keys=True))
        shutil.rmtree(target, ignore_errors=True)
        os.replace(tmp, target)

    def download(self, prefix: str, manifest: dict, dest: Path) -> None:
        """Copy the manifest's files into `dest`; a link, or a file of another size, is refused before copying."""
        top = (self.base / prefix).resolve()
        for rel, entry in manifest.items():
            src = self.base / prefix / rel
            if src.is_symlink() or (src.exists() and not src.resolve().is_relative_to(top)):
                raise PublishError(f"{rel} on mirror {self.base / prefix} is a link; refused")
            if not src.exists():
                continue  # verify_manifest names it
            if src.stat().st_size != entry["size"]:
                raise PublishError(f"{rel} on mirror {self.base / prefix} is {src.stat().st_size} bytes, its "
                                   f"manifest says {entry['size']}; refused")
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dest / rel)


class S3Mirror:
    """A mirror in an S3 bucket (`s3://bucket/prefix`); the endpoint comes from AWS_ENDPOINT_URL if set."""

    def __init__(self, url: str):
        import boto3  # only s3:// mirrors need it

        bucket, _, prefix = url.removeprefix("s3://").partition("/")
        if not bucket:
            raise ValueError(f"remote {url!r} names no bucket")
        self.bucket, self.prefix = bucket, prefix.strip("/")
        self.client = boto3.client("s3", endpoint_url=os.environ.get("AWS_ENDPOINT_URL") or None)

    def _key(self, *parts: str) -> str:
        return "/".join(p for p in (self.prefix, *parts) if p)

    @contextlib.contextmanager
    def _s3_errors(self):
        """botocore's errors (no credentials, no such bucket, refused) as one PublishError naming the mirror."""
        from botocore.exceptions import BotoCoreError, ClientError  # with boto3, for s3:// only

        try:
            yield
        except (BotoCoreError, ClientError) as err:
            raise PublishError(f"S3 mirror s3://{self.bucket}/{self.prefix}: {err}") from None

    def read_manifest(self, prefix: str) -> dict | None:
        from botocore.exceptions import ClientError

        with self._s3_errors():
            try:
                body = self.client.get_object(Bucket=self.bucket, Key=self._key(prefix, MANIFEST))["Body"].read()
            except ClientError as err:
                if err.response.get("Error", {}).get("Code") in ("NoSuchKey", "404"):
                    return None
                raise
        return manifest_files(json.loads(body), f"s3://{self.bucket}/{self._key(prefix, MANIFEST)}")

    def upload(self, root: Path, prefix: str, manifest: dict) -> None:
        with self._s3_errors():
            for rel in manifest:
                self.client.upload_file(str(root / rel), self.bucket, self._key(prefix, rel))
            body = json.dumps({"files": manifest}, indent=1, sort_keys=True).encode()
            self.client.put_object(Bucket=self.bucket, Key=self._key(prefix, MANIFEST), Body=body)

    def download(self, prefix: str, manifest: dict, dest: Path) -> None:
        with self._s3_errors():
            for rel in manifest:
                (dest / rel).parent.mkdir(parents=True, exist_ok=True)
                self.client.download_file(self.bucket, self._key(prefix, rel), str(dest / rel))


def open_mirror(remote: str) -> DirectoryMirror | S3Mirror:
    """A mirror for a directory path / file:// URL or an s3:// URL."""
    if remote.startswith("s3://"):
        return S3Mirror(remote)
    if "://" in remote and not remote.startswith("file://"):
        raise ValueError(f"remote {remote!r}: use a directory, file:// or s3:// URL")
    return DirectoryMirror(remote)


def _hub_error(err: Exception) -> PublishError:
    first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return PublishError(f"cannot reach the Hugging Face Hub ({type(err).__name__}: {first}); "
                        "use --remote for a mirror")


@contextlib.contextmanager
def _hub_errors():
    """Network, auth and offline errors of the Hub as one PublishError (clothflat's own pass through)."""
    try:
        yield
    except PublishError:
        raise
    except Exception as err:  # noqa: BLE001 - huggingface_hub, requests and httpx each raise their own types
        raise _hub_error(err) from None


def _hub_push(root: Path, repo_id: str, version: str, manifest: dict) -> str:
    api = HfApi()
    with _hub_errors():
        refs = api.list_repo_refs(repo_id, repo_type="dataset") if api.repo_exists(repo_id, repo_type="dataset") \
            else None
        if refs is not None and version in {t.name for t in refs.tags}:
            if _hub_manifest(repo_id, version) == manifest:
                return f"hf://datasets/{repo_id}@{version} (already published, identical)"
            raise PublishError(f"{repo_id} {version} is already on the Hub with different content; bump the version")
        api.create_repo(repo_id, repo_type="dataset", exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copytree(root, tmp, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".*"))
            (Path(tmp) / MANIFEST).write_text(json.dumps({"files": manifest}, indent=1, sort_keys=True))
            api.upload_folder(folder_path=tmp, repo_id=repo_id, repo_type="dataset",
                              commit_message=f"clothflat dataset {version}")
        api.create_tag(repo_id, tag=version, repo_type="dataset")
    return f"hf://datasets/{repo_id}@{version}"


def _hub_manifest(repo_id: str, version: str) -> dict:
    """The checked manifest of a version on the Hub (`manifest_files`), fetched alone."""
    with _hub_errors():
        try:
            path = hf_hub_download(repo_id, MANIFEST, repo_type="dataset", revision=version)
        except RemoteEntryNotFoundError:  # offline raises LocalEntryNotFoundError: "cannot reach"
            raise PublishError(f"{repo_id} {version} on the Hub has no {MANIFEST}") from None
    return manifest_files(read_json(path), f"{repo_id} {version} on the Hub")


def _hub_download(repo_id: str, version: str, staging: Path) -> None:
    """The files of a version on the Hub into `staging` (its manifest, already read, left out)."""
    with _hub_errors():
        snapshot_download(repo_id, repo_type="dataset", revision=version, local_dir=staging,
                          ignore_patterns=[MANIFEST])
    shutil.rmtree(staging / ".cache", ignore_errors=True)
