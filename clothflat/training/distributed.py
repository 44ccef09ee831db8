"""Data-parallel training across processes: started by `torchrun` (one per GPU), or by `launch` here
(`clothflat train --nproc=N ...`), which serves the ranks' rendezvous store on 127.0.0.1 only (torchrun's
own store listens on every interface: torch's TCPStore ignores the host it is given, measured with
torch 2.11).

Each rank draws its own windows (seeded by (seed, step, rank)), gradients are averaged across ranks before
every optimizer step, and rank 0 alone logs and saves; the update is that of one process at the combined
batch up to the free-nats clamp, which applies per rank. Without torchrun's environment everything here is
a no-op and a run is byte-for-byte the single-process one.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import torch
import torch.distributed as dist

STORE_FD = "CLOTHFLAT_STORE_FD"  # rank 0's inherited listening socket (launch)


def rank_device(device: str) -> str:
    """`cuda` means this rank's GPU (LOCAL_RANK) when there are several ranks; other devices are kept."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and str(device) == "cuda":
        return f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    return device


def init(device: str) -> tuple[int, int]:
    """(rank, world size): under torchrun (WORLD_SIZE > 1) the process group is joined (nccl on CUDA, gloo
    otherwise); (0, 1) without it."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    if not dist.is_initialized():
        backend = "nccl" if str(device).startswith("cuda") else "gloo"
        if STORE_FD in os.environ:  # started by `launch`: rank 0 serves the store on the socket it inherited
            rank = int(os.environ["RANK"])
            fd = int(os.environ[STORE_FD]) if rank == 0 else None
            store = dist.TCPStore(os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), world, rank == 0,
                                  master_listen_fd=fd)
            dist.init_process_group(backend, store=store, rank=rank, world_size=world)
        else:  # torchrun's environment
            dist.init_process_group(backend)
    return dist.get_rank(), dist.get_world_size()


def launch(nproc: int, argv: list[str], host: str = "127.0.0.1") -> int:
    """Run `clothflat train ARGV` as `nproc` ranks on this machine, their store and gloo on `host` (loopback);
    returns the first non-zero exit status, or 0."""
    if nproc < 1:
        raise ValueError(f"--nproc={nproc} must be >= 1")
    server = socket.create_server((host, 0))
    port = server.getsockname()[1]
    procs = []
    try:
        for rank in range(nproc):
            env = {**os.environ, "RANK": str(rank), "LOCAL_RANK": str(rank), "WORLD_SIZE": str(nproc),
                   "LOCAL_WORLD_SIZE": str(nproc), "MASTER_ADDR": host, "MASTER_PORT": str(port),
                   "GLOO_SOCKET_IFNAME": os.environ.get("GLOO_SOCKET_IFNAME", "lo"), STORE_FD: str(server.fileno())}
            procs.append(subprocess.Popen([sys.executable, "-m", "clothflat.cli", "train", *argv], env=env,
                                          pass_fds=(server.fileno(),) if rank == 0 else ()))
        codes = [p.wait() for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        server.close()
    return next((c for c in codes if c), 0)


def barrier() -> None:
    if dist.is_initialized():
        dist.barrier()


def broadcast_parameters(module: torch.nn.Module) -> None:
    """Rank 0's weights and buffers on every rank (the seeded initialisation already agrees; this makes sure)."""
    for tensor in module.state_dict().values():
        dist.broadcast(tensor, 0)


def average_gradients(module: torch.nn.Module, world: int) -> None:
    """Replace every gradient by its mean over the ranks (one flat all-reduce)."""
    grads = [p.grad for p in module.parameters() if p.grad is not None]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    offset = 0
    for g in grads:
        g.copy_(flat[offset: offset + g.numel()].view_as(g))
        offset += g.numel()


def mean(value: float, device) -> float:
    """The mean of a number over the ranks."""
    t = torch.tensor([float(value)], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return float(t) / dist.get_world_size()


def any_rank(flag: bool, device) -> bool:
    """Whether `flag` holds on any rank (so that all ranks stop at the same update)."""
    t = torch.tensor([int(flag)], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t)


def in_sync(module: torch.nn.Module, device) -> bool:
    """Whether every rank holds the same weights (their checksums agree exactly)."""
    total = torch.stack([p.detach().double().sum() for p in module.parameters()]).sum().reshape(1).to(device)
    low, high = total.clone(), total.clone()
    dist.all_reduce(low, op=dist.ReduceOp.MIN)
    dist.all_reduce(high, op=dist.ReduceOp.MAX)
    return bool(low == high)


def close() -> None:
    if dist.is_initialized():
        dist.destroy_process_group()
