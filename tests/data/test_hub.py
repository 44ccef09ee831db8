import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

from clothflat.cli import main
from clothflat.data.hub import PublishError, build_manifest, dataset_digest, pull, push


@pytest.fixture(scope="module")
def s3_server():
    """moto's standalone S3 server on a free loopback port, with a bucket."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([os.path.join(os.path.dirname(sys.executable), "moto_server"), "-H", "127.0.0.1",
                               "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    endpoint = f"http://127.0.0.1:{port}"
    env = {"AWS_ENDPOINT_URL": endpoint, "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "test",
           "AWS_DEFAULT_REGION": "us-east-1"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        deadline = time.time() + 30
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.2)
        import boto3

        boto3.client("s3").create_bucket(Bucket="clothflat-test")
        yield "s3://clothflat-test/mirror"
    finally:
        server.terminate()
        server.wait()
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.mark.parametrize("kind", ["directory", "s3"])
def test_push_pull_round_trip_is_bit_identical(dataset, tmp_path, kind, request):
    remote = str(tmp_path / "mirror") if kind == "directory" else request.getfixturevalue("s3_server")
    where = push(dataset, "lab/unit", "v0.1.0", remote=remote)
    assert "v0.1.0" in where
    out = pull("lab/unit", "v0.1.0", tmp_path / "pulled", remote=remote)
    assert dataset_digest(out) == dataset_digest(dataset)
    assert build_manifest(out).keys() == build_manifest(dataset).keys()
    # the same content again is a no-op, changed content under the same version is refused
    assert "identical" in push(dataset, "lab/unit", "v0.1.0", remote=remote)
    changed = tmp_path / "changed"
    shutil.copytree(dataset, changed)
    (changed / "README.md").write_text("edited card")
    with pytest.raises(PublishError, match="different content"):
        push(changed, "lab/unit", "v0.1.0", remote=remote)


def test_corrupted_mirror_file_is_detected_on_pull(dataset, tmp_path):
    remote = tmp_path / "mirror"
    push(dataset, "lab/unit", "0.1.0", remote=str(remote))
    victim = next((remote / "lab/unit/v0.1.0/data").rglob("*.parquet"))
    raw = bytearray(victim.read_bytes())
    raw[len(raw) // 2] ^= 0x01
    victim.write_bytes(bytes(raw))
    with pytest.raises(PublishError, match="checksum"):
        pull("lab/unit", "v0.1.0", tmp_path / "bad", remote=str(remote))
    assert not (tmp_path / "bad").exists()  # nothing half-pulled is left behind


def test_version_must_match_and_be_semver(dataset, tmp_path):
    with pytest.raises(PublishError, match="records version v0.1.0"):
        push(dataset, "lab/unit", "v0.2.0", remote=str(tmp_path))
    with pytest.raises(ValueError, match="semver"):
        push(dataset, "lab/unit", "latest", remote=str(tmp_path))
    with pytest.raises(FileNotFoundError):
        pull("lab/unit", "v9.9.9", tmp_path / "none", remote=str(tmp_path))


def test_unreachable_hub_gives_a_one_line_error(dataset, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    code = main(["dataset", "pull", "lab/unit", "--version", "v0.1.0", "--out", str(tmp_path / "hub")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Hugging Face Hub" in err and len(err.splitlines()) == 1
    code = main(["dataset", "push", str(dataset), "lab/unit", "--version", "v0.1.0"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "Hugging Face Hub" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("repo_id", ["../../escape", "lab/unit/../../x", "bad repo", "noslash", "/abs/path"])
def test_a_repo_id_that_is_not_owner_name_is_refused(dataset, tmp_path, repo_id):
    with pytest.raises(ValueError, match="not owner/name"):
        push(dataset, repo_id, "v0.1.0", remote=str(tmp_path / "mirror"))
    with pytest.raises(ValueError, match="not owner/name"):
        pull(repo_id, "v0.1.0", tmp_path / "out", remote=str(tmp_path / "mirror"))
    assert not (tmp_path / "mirror").exists() and not (tmp_path.parent / "escape").exists()


def test_an_s3_mirror_that_cannot_be_reached_is_one_named_error(dataset, tmp_path, s3_server):
    missing = "s3://no-such-bucket/mirror"
    with pytest.raises(PublishError, match="S3 mirror s3://no-such-bucket/mirror: .*NoSuchBucket"):
        push(dataset, "lab/unit", "v0.1.0", remote=missing)
    with pytest.raises(PublishError, match="S3 mirror s3://no-such-bucket/mirror"):
        pull("lab/unit", "v0.1.0", tmp_path / "out", remote=missing)
    assert not (tmp_path / "out").exists()
