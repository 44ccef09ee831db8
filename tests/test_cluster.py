"""Local Ray clusters listen on loopback only."""

import ipaddress

import psutil
import pytest

from clothflat.cluster import LOOPBACK, init_ray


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


def _is_loopback(address: str) -> bool:
    ip = ipaddress.ip_address(address)
    return ip.is_loopback or bool(getattr(ip, "ipv4_mapped", None) and ip.ipv4_mapped.is_loopback)
