"""Ray for generation and evaluation: a running cluster by address, or a local one that listens on loopback.

Ray binds a new node to the machine's network address, and rewrites an explicit 127.0.0.1 to it too
(`services.resolve_ip_for_localhost`), except where it treats the platform as single-node (Windows, macOS:
`RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`). clothflat's local clusters, and drivers joining a loopback cluster,
switch that off so that every Ray process is told 127.0.0.1, and start no dashboard.
"""

from __future__ import annotations

import os

LOOPBACK = "127.0.0.1"
SINGLE_NODE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # "0": Ray keeps every address on loopback


def use_loopback() -> None:
    """Make Ray nodes started from this process (and its children) take 127.0.0.1 as their address."""
    os.environ[SINGLE_NODE_ENV] = "0"  # for Ray processes started from here
    from ray._private import ray_constants

    ray_constants.ENABLE_RAY_CLUSTER = False  # read when Ray picks a node address (ray may be imported already)


def init_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to the Ray cluster at `address` ("auto", "HOST:PORT"), or start a new local one on loopback
    (without an address Ray itself would join whatever local cluster `RAY_ADDRESS` or its last-cluster file
    names, e.g. another user's)."""
    import ray  # optional: only the Ray backends need it

    if ray.is_initialized():
        return
    options = {"include_dashboard": False, "log_to_driver": False}
    if address is None or address.split(":")[0] in (LOOPBACK, "localhost"):
        use_loopback()
        options["_node_ip_address"] = LOOPBACK
    if address is None:  # "local": a new cluster of our own, never one some other process left running
        ray.init(address="local", num_cpus=num_cpus, **options)
    else:
        ray.init(address=address, **options)
