"""The Ray executor opens no door: a local Ray sweep listens on loopback only, and an address with
no cluster behind it fails at once with one ``error:`` line."""

from __future__ import annotations

import ipaddress
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tailwncs.experiments.sweep import sweep

pytest.importorskip("ray")

SPEC = dict(
    base="paper",
    methods=["V1"],
    runs=4,
    horizon=30,
    seed=2,
    chunk_runs=1,
    system={"plant": "mountain_car"},
    axes={"num_systems": [2]},
)


def _descendants(root: int) -> set[int]:
    """``root`` and every process below it, from /proc/<pid>/stat's parent ids."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            parent[int(d.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found, frontier = {root}, [root]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p and c not in found]
        found.update(kids)
        frontier.extend(kids)
    return found


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    try:
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                out.add(target[8:-1])
    except OSError:
        pass
    return out


def _hex_address(text: str) -> str:
    """The address of a /proc/net/tcp{,6} entry (little-endian 32-bit words)."""
    raw = bytes.fromhex(text)
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(words))


def listening_sockets(pids: set[int]) -> list[tuple[int, str, int]]:
    """(pid, address, port) of every TCP socket in LISTEN state (and every bound UDP socket) owned by ``pids``."""
    owner = {ino: pid for pid in pids for ino in _socket_inodes(pid)}
    found = []
    for table, listen_state in (("tcp", "0A"), ("tcp6", "0A"), ("udp", "07"), ("udp6", "07")):
        try:
            lines = Path(f"/proc/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            local, state, inode = cols[1], cols[3], cols[9]
            if state != listen_state or inode not in owner:
                continue
            addr, port = local.split(":")
            found.append((owner[inode], _hex_address(addr), int(port, 16)))
    return found


def _loopback(addr: str) -> bool:
    ip = ipaddress.ip_address(addr)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def test_listing_sees_a_socket_on_all_interfaces() -> None:
    """The check itself can fail: a socket bound to 0.0.0.0 by this process is listed as such."""
    s = socket.socket()
    s.bind(("0.0.0.0", 0))
    s.listen()
    try:
        port = s.getsockname()[1]
        mine = [x for x in listening_sockets({os.getpid()}) if x[2] == port]
        assert mine and mine[0][1] == "0.0.0.0" and not _loopback(mine[0][1])
    finally:
        s.close()


def test_local_ray_sweep_listens_on_loopback_only(tmp_path: Path) -> None:
    seen: list[tuple[int, str, int]] = []

    def sample(chunk) -> None:  # noqa: ANN001
        seen.extend(listening_sockets(_descendants(os.getpid())))

    table = sweep(SPEC, tmp_path / "ray", executor="ray", progress=False, on_chunk=sample)
    assert table.num_rows == 4
    assert seen, "no listening socket of the Ray processes was seen: the check saw nothing"
    exposed = sorted({(pid, a, p) for pid, a, p in seen if not _loopback(a)})
    assert not exposed, f"Ray listens beyond loopback: {exposed}"


def test_unreachable_address_fails_fast(tmp_path: Path) -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nobody listens there now
    spec = tmp_path / "s.toml"
    spec.write_text('methods = ["V1"]\nruns = 2\nhorizon = 10\nchunk_runs = 1\n[axes]\nnum_systems = [2]\n')
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "tailwncs", "sweep", str(spec), "--out", str(tmp_path / "o")]
        + ["--executor", "ray", "--address", f"127.0.0.1:{port}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert f"127.0.0.1:{port}" in lines[0]
    assert elapsed < 30, elapsed


def test_killed_ray_worker_is_retried_with_identical_rows(tmp_path: Path) -> None:
    """SIGKILL a Ray worker while it runs a chunk: Ray retries the task and the rows equal a local run."""
    import signal

    spec = {**SPEC, "runs": 6, "horizon": 50000, "axes": {"num_systems": [21]}}  # ~0.5 s a chunk
    killed: list[int] = []

    def running_chunk_workers() -> list[int]:
        pids = []
        for pid in _descendants(os.getpid()) - {os.getpid()}:
            try:
                title = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]
            except OSError:
                continue
            if title.startswith(b"ray::run_chunk"):
                pids.append(pid)
        return pids

    def kill_one(chunk) -> None:  # noqa: ANN001
        deadline = time.monotonic() + 20
        while not killed and time.monotonic() < deadline:
            workers = running_chunk_workers()
            if workers:
                os.kill(workers[0], signal.SIGKILL)
                killed.append(workers[0])
            else:
                time.sleep(0.02)

    ray_rows = sweep(spec, tmp_path / "ray", executor="ray", progress=False, on_chunk=kill_one)
    assert killed, "no running chunk worker was found to kill"
    local = sweep(spec, tmp_path / "local", progress=False)
    assert sorted(map(str, ray_rows.to_pylist())) == sorted(map(str, local.to_pylist()))
