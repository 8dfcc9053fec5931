"""The Ray executor of :mod:`.sweep`: one Ray task per chunk, on this machine or on a cluster.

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

import ipaddress
import os
import socket
from collections.abc import Callable, Sequence
from typing import Any

from ..errors import ClusterUnreachableError, InvalidInputError, TailwncsError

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


def run_ray(
    scenarios: Sequence[Any],
    todo: Sequence[Any],
    horizon: int,
    seed: int,
    address: str | None,
    done: Callable[[Any, dict], None],
) -> None:
    """Runs every chunk of ``todo`` as a Ray task and hands each result to ``done`` as it arrives."""
    try:
        import ray
    except ImportError:
        raise InvalidInputError("the ray executor needs the `ray` extra: pip install 'tailwncs[ray]'") from None
    started = False
    if not ray.is_initialized():
        if address is None:
            _start_local(ray)
        else:
            check_reachable(address)
            _join(ray, address)
        started = True
    try:
        if not todo:
            return
        from .sweep import run_chunk

        remote = ray.remote(run_chunk)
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
