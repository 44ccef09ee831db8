"""Local Ray clusters listen on loopback only, and a two-node loopback cluster gives the same data and evaluation."""

import ipaddress
import subprocess
import sys
import time

import psutil
import pytest

from clothflat.cluster import LOOPBACK, init_ray, use_loopback
from clothflat.data.generate import generate
from clothflat.data.hub import dataset_digest
from clothflat.eval.evaluate import evaluate

pytestmark = pytest.mark.xdist_group("ray")  # Ray clusters start one at a time (tests run in two workers)


def test_a_local_ray_cluster_binds_to_loopback_only():
    ray = pytest.importorskip("ray")
    init_ray(num_cpus=1)
    try:
        assert [n["NodeManagerAddress"] for n in ray.nodes()] == [LOOPBACK]
        assert ray.get_runtime_context().gcs_address.startswith(LOOPBACK + ":")
        ray_pids = {p.pid for p in psutil.Process().children(recursive=True)}
        listening = [c for c in psutil.net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN and c.pid in ray_pids]
        assert listening, "the cluster's processes should listen somewhere"
        addresses = {c.laddr.ip for c in listening}
        assert all(_is_loopback(a) for a in addresses), sorted(addresses)
    finally:
        ray.shutdown()


def test_a_local_cluster_is_our_own_even_when_another_is_running(tmp_path):
    ray = pytest.importorskip("ray")
    ready = tmp_path / "other.address"
    other = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from ray.cluster_utils import Cluster; from clothflat.cluster import use_loopback; "
        "use_loopback(); c = Cluster(initialize_head=True, head_node_args={'num_cpus': 1, "
        "'node_ip_address': '127.0.0.1', 'include_dashboard': False}); "
        "open(sys.argv[1], 'w').write(c.address); time.sleep(120)"), str(ready)])
    try:
        deadline = time.time() + 90
        while not (ready.exists() and ready.read_text()) and time.time() < deadline and other.poll() is None:
            time.sleep(0.5)
        assert ready.exists(), "the other cluster did not start"
        init_ray(num_cpus=1)  # Ray alone would join the other one (its last-cluster file names it)
        try:
            assert ray.get_runtime_context().gcs_address != ready.read_text()
        finally:
            ray.shutdown()
    finally:
        other.kill()
        other.wait()


def test_a_two_node_loopback_cluster_generates_the_same_bytes_and_evaluates_alike(dataset, recipe, tmp_path):
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    use_loopback()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "node_ip_address": LOOPBACK,
                                                            "include_dashboard": False})
    cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK)
    try:
        assert cluster.address.startswith(LOOPBACK + ":")
        out = generate(recipe, tmp_path / "two-nodes", backend="ray", ray_address=cluster.address, progress=False)
        on_cluster = evaluate("oracle", episodes=4, steps=3, seed=2, workers=2, backend="ray",
                              ray_address=cluster.address)
        nodes = [n for n in ray.nodes() if n["Alive"]]
        assert len(nodes) == 2 and {n["NodeManagerAddress"] for n in nodes} == {LOOPBACK}
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert dataset_digest(out) == dataset_digest(dataset)
    local = evaluate("oracle", episodes=4, steps=3, seed=2, workers=1)
    for key in ("bank_index", "nc", "ni", "actions", "mispick"):
        assert [e[key] for e in on_cluster["episodes"]] == [e[key] for e in local["episodes"]], key


def _is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    return ip.is_loopback or bool(getattr(ip, "ipv4_mapped", None) and ip.ipv4_mapped.is_loopback)
