"""The executors of :mod:`.sweep`: they own the running of chunks (a chunk is runs ``start ..
start + runs - 1`` of one method on one cell, a pure function of (scenario, method, seed, run
range)), one after another here (``local``) or one Ray task per chunk, on this machine or on a
cluster (``ray``).

**On this machine (no address)** Ray is started on loopback only. Ray 2.61 binds its servers (GCS,
raylet, object manager, core workers, the runtime-env agent) to the node's IP address, which on
Linux is the machine's external address, and several to all interfaces; its security model
assumes a trusted network (anyone who reaches the GCS can submit work). Ray's single-machine mode,
which it uses by default on macOS and Windows (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: "no
cluster"), makes the node's IP the loopback address, and since ray-project/ray#59852 every server
binds to the node IP rather than 0.0.0.0, so the whole instance listens on 127.0.0.1. The
dashboard is not started. The switch is set for Ray's processes while they start and restored
after; ``tests/test_ray_loopback.py`` lists the listening sockets of every Ray process during a
sweep and fails on any non-loopback one. If Ray comes up on another address anyway (a Ray
instance this process had already started, or a Ray version that behaves otherwise), the sweep
stops with an error before any task runs.

**On a cluster (``address``)** the address is checked first: a TCP connection to the GCS must open
within ``CONNECT_TIMEOUT`` seconds, or :class:`ClusterUnreachableError` names the address at once
(otherwise Ray retries for minutes, printing its own time-out warnings). Where something answers
that is not a Ray GCS (a proxy, another service), Ray's own handshake gives up after about 20 s;
its once-a-second warnings are held back and the failure is the same one-line error.
"""

from __future__ import annotations

import contextlib
import functools
import ipaddress
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ClusterUnreachableError, InvalidInputError, TailwncsError
from ..scenario import Scenario
from ..sim import METRICS, Result, simulate

#: Where chunks run.
EXECUTORS = ("local", "ray")
#: The metrics of every row of a chunk (one row per run).
ROW_METRICS = (*METRICS, "fairness", "ca_differs", "diverged_slot")


@dataclass(frozen=True)
class Chunk:
    """Runs ``start .. start + runs - 1`` of one method on one cell."""

    cell: int
    method: str
    start: int
    runs: int


def run_chunk(scenario: Scenario, chunk: Chunk, horizon: int, seed: int) -> dict[str, np.ndarray]:
    """The rows of one chunk: a pure function of (scenario, method, seed, run range)."""
    res = simulate(scenario, chunk.method, runs=chunk.runs, horizon=horizon, seed=seed, run_offset=chunk.start)
    return chunk_rows(res, chunk.start)


def chunk_rows(res: Result, start: int) -> dict[str, np.ndarray]:
    """One row per run: the run index, every metric, the fairness (the standard deviation of the
    systems' totals), the share of slots the scheduler differed from max-age, the divergence slot."""
    per_system_total = res.comm_cost + res.stability_cost + res.control_cost
    with np.errstate(invalid="ignore"):
        fairness = per_system_total.std(axis=1) if res.num_systems > 1 else np.zeros(res.runs)
    rows: dict[str, np.ndarray] = {"run": np.arange(start, start + res.runs, dtype=np.int64)}
    for m in METRICS:
        rows[m] = res.per_run(m)
    rows["fairness"] = fairness
    rows["ca_differs"] = res.ca_differs / res.horizon
    rows["diverged_slot"] = res.diverged_slot.astype(np.int64)
    return rows


#: Seconds to wait for a TCP connection to a cluster's GCS before giving up.
CONNECT_TIMEOUT = 5.0
#: Ray's own "no cluster" switch (read by ray._private.ray_constants at import, and by the processes
#: Ray starts).
_SINGLE_NODE_VAR = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return host == "localhost"


def _split_address(address: str) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` or ``ray://HOST:PORT``; InvalidInputError otherwise."""
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InvalidInputError(f"invalid `address`: expected HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raises ClusterUnreachableError unless a TCP connection to the cluster's address opens."""
    if address == "auto":
        try:
            from ray._private import services

            resolved = services.canonicalize_bootstrap_address_or_die("auto")
        except Exception:  # noqa: BLE001 - Ray raises ConnectionError or its own types here
            raise ClusterUnreachableError(
                "no Ray cluster found for address 'auto' (none was started on this machine with `ray start`)"
            ) from None
        address = str(resolved)
    host, port = _split_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise ClusterUnreachableError(f"Ray cluster at {address!r} is unreachable ({reason})") from None


def _start_local(ray: Any) -> None:
    """ray.init on loopback only (see the module docstring)."""
    from ray._private import ray_constants

    saved_env = os.environ.get(_SINGLE_NODE_VAR)
    saved_const = ray_constants.ENABLE_RAY_CLUSTER
    os.environ[_SINGLE_NODE_VAR] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        ray.init(address="local", include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved_const
        if saved_env is None:
            os.environ.pop(_SINGLE_NODE_VAR, None)
        else:
            os.environ[_SINGLE_NODE_VAR] = saved_env
    ip = ray.util.get_node_ip_address()
    if not _is_loopback(ip):
        ray.shutdown()
        raise TailwncsError(
            f"the local Ray executor came up on {ip}, not on loopback, so other hosts could reach it; "
            "use the local executor, or start a cluster yourself and pass its --address"
        )


def _join(ray: Any, address: str) -> None:
    """ray.init on a cluster, with the C++ core's retry warnings (written to fd 2) held back; they
    are dropped on success and summarised by one error on failure."""
    import tempfile

    with tempfile.TemporaryFile() as held:
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
        except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError or its own types
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ClusterUnreachableError(
                f"Ray cluster at {address!r} did not answer as a Ray cluster ({reason})"
            ) from None
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise InvalidInputError("the ray executor needs the `ray` extra: pip install 'tailwncs[ray]'") from None
    return ray


def _connect(ray: Any, address: str | None) -> None:
    """Ray on loopback (no address) or the cluster at ``address``."""
    if address is None:
        _start_local(ray)
    else:
        check_reachable(address)
        _join(ray, address)


@contextlib.contextmanager
def session(executor: str, address: str | None = None) -> Iterator[None]:
    """One Ray instance for every sweep inside the block (an ablation is 32 sweeps, and starting
    Ray takes seconds): started on loopback or joined at ``address`` once, shut down at the end.
    Nothing to do for the local executor, or when Ray is already up."""
    if executor != "ray":
        yield
        return
    ray = _ray()
    if ray.is_initialized():
        yield
        return
    _connect(ray, address)
    try:
        yield
    finally:
        ray.shutdown()


@functools.cache
def _remote_run_chunk(ray: Any) -> Any:
    """``run_chunk`` as a Ray remote function, made once per process: Ray exports a function once
    per remote object, so one per sweep would ship it again for each of an ablation's 32 sweeps."""
    return ray.remote(run_chunk)


def run_ray(
    scenarios: Sequence[Any],
    todo: Sequence[Any],
    horizon: int,
    seed: int,
    address: str | None,
    done: Callable[[Any, dict], None],
) -> None:
    """Runs every chunk of ``todo`` as a Ray task and hands each result to ``done`` as it arrives
    (on the instance of an enclosing :func:`session`, else on one started for this call)."""
    ray = _ray()
    started = False
    if not ray.is_initialized():
        _connect(ray, address)
        started = True
    try:
        if not todo:
            return
        remote = _remote_run_chunk(ray)
        # The scenarios go to the object store once; tasks get references.
        refs = {i: ray.put(s) for i, s in enumerate(scenarios)}
        pending = {remote.remote(refs[c.cell], c, horizon, seed): c for c in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for r in ready:
                done(pending.pop(r), ray.get(r))
    finally:
        if started:
            ray.shutdown()


def run_chunks(
    executor: str,
    scenarios: Sequence[Scenario],
    todo: Sequence[Chunk],
    horizon: int,
    seed: int,
    address: str | None,
    done: Callable[[Chunk, dict], None],
) -> None:
    """Runs every chunk of ``todo`` on ``executor`` and hands each result to ``done`` as it arrives
    (in order locally, in completion order on Ray; the rows do not depend on which)."""
    if executor == "local":
        for chunk in todo:
            done(chunk, run_chunk(scenarios[chunk.cell], chunk, horizon, seed))
    elif executor == "ray":
        run_ray(scenarios, todo, horizon, seed, address, done)
    else:
        raise InvalidInputError(f"invalid `executor`: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
