"""Limits before allocation and the last line of defence at the bindings (issue 11, in part):
sizes that drive memory or time are refused with a ResourceLimitError naming the parameter, and a
panic in the Rust core reaches Python as InternalError."""

from __future__ import annotations

import numpy as np
import pytest

import tailwncs
from tailwncs import InternalError, InvalidInputError, ResourceLimitError, Scenario, _tailcore, kernels

MC = Scenario.paper(2, system={"plant": "mountain_car"})


def test_resource_limit_error_is_a_value_error() -> None:
    assert issubclass(ResourceLimitError, InvalidInputError)
    assert issubclass(ResourceLimitError, ValueError)


@pytest.mark.parametrize(
    ("kwargs", "param"),
    [
        # 2^62 slots: refused at once instead of running for ever (with or without trajectories)
        ({"runs": 1, "horizon": 2**62, "trajectories": True}, "horizon"),
        ({"runs": 1, "horizon": 2**62}, "horizon"),
        # 2^40 runs: the per-run outputs alone would need terabytes
        ({"runs": 2**40, "horizon": 10}, "horizon"),
        ({"runs": 2**36, "horizon": 1}, "runs"),
        # trajectories of 2,000 runs x 10^6 slots: about 220 TiB
        ({"runs": 2000, "horizon": 10**6, "trajectories": True}, "trajectories"),
        ({"runs": 2, "horizon": 10, "threads": 100000}, "threads"),
    ],
)
def test_sizes_are_refused_before_allocation(kwargs: dict, param: str) -> None:
    with pytest.raises(ResourceLimitError, match=f"`{param}`"):
        tailwncs.simulate(MC, "V1", seed=0, **kwargs)


def test_within_the_limits_still_runs() -> None:
    res = tailwncs.simulate(MC, "V1", runs=3, horizon=20, seed=0, trajectories=True, threads=2)
    assert res.trajectories[0]["x"].shape == (20, 2, 2)


def test_kernel_matrix_size_is_refused() -> None:
    t = np.arange(1e5)
    with pytest.raises(ResourceLimitError, match="t1, t2"):
        kernels.periodic_kernel(t, t, 1.0, 1.0, 50.0)
    assert kernels.periodic_kernel(t[:3], t[:4], 1.0, 1.0, 50.0).shape == (3, 4)


def test_a_panic_becomes_internal_error() -> None:
    with pytest.raises(InternalError, match="boom 42"):
        _tailcore._panic_for_test("boom 42")
    assert not issubclass(InternalError, ValueError)  # a bug, not bad input


def test_ctrl_c_interrupts_a_long_simulate() -> None:
    """SIGINT during a long simulate (about a minute of work) raises KeyboardInterrupt promptly:
    the binding polls for signals every 50 ms and the core checks its cancellation flag every
    16 slots. The bound of 5 s is generous for a loaded 2-core machine; the point is that the
    call does not run to its end."""
    import signal
    import subprocess
    import sys
    import time

    code = (
        "import signal, sys, time, tailwncs\n"
        # A shell that starts a job in the background without job control ignores SIGINT in it, and
        # an ignored signal stays ignored in the child: install Python's own handler explicitly.
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "sc = tailwncs.Scenario.paper(50, system={'plant': 'mountain_car'})\n"
        "print('ready', flush=True)\n"
        "try:\n"
        "    tailwncs.simulate(sc, 'Full', runs=400, horizon=100000, seed=0)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "    sys.exit(3)\n"
        "sys.exit(0)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(1.5)
    proc.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    try:
        rc = proc.wait(timeout=30)
    finally:
        proc.kill()
    elapsed = time.monotonic() - t0
    assert rc == 3, rc
    assert "interrupted" in proc.stdout.read()
    assert elapsed < 5.0, elapsed
