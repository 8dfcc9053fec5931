"""Every SIMD path of the core gives the same bits: ``TAILWNCS_SIMD`` forces a path per process, so
each path runs in its own interpreter and the outputs are compared bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import tailwncs

#: A V2 run (ARIMA lane batch, MLP policy, Box-Muller stream), a Full run (GPR, control-aware) and
#: a voi run (the value of information's batched tail moments).
CODE = """
import json, sys
import numpy as np
import tailwncs
out = {"paths": tailwncs.simd_paths()}
for name, method in (("V2", "V2"), ("Full", "Full"), ("voi", tailwncs.Method("voi", "kalman", "aware"))):
    sc = tailwncs.Scenario.paper(6, system={"plant": "mountain_car"})
    r = tailwncs.simulate(sc, method, runs=2, horizon=120, seed=3, trajectories=[1])
    out[name] = [np.asarray(getattr(r, k)).tobytes().hex() for k in ("stability_cost", "control_cost", "aoi")]
    out[name] += [np.asarray(v).tobytes().hex() for _, v in sorted(r.trajectories[1].items())]
json.dump(out, sys.stdout)
"""


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def _paths() -> list[str]:
    flags = _cpu_flags()
    paths = ["portable"]
    if {"avx2", "fma"} <= flags:
        paths.append("avx2")
    if "avx512f" in flags:
        paths.append("avx512")
    return paths


def _run(path: str) -> dict:
    env = {**os.environ, "TAILWNCS_SIMD": path}
    proc = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_every_simd_path_gives_the_same_bits() -> None:
    results = {p: _run(p) for p in _paths()}
    for p, r in results.items():
        assert r["paths"]["requested"] == p
        want = {"portable": "portable x4", "avx2": "avx2 x4", "avx512": "avx512 x8"}[p]
        assert r["paths"]["arima_lanes"] == want
        assert r["paths"]["voi"] == r["paths"]["mlp"] == r["paths"]["rng"] == p
    base = results["portable"]
    for p, r in results.items():
        for method in ("V2", "Full", "voi"):
            assert r[method] == base[method], f"{method}: {p} differs from portable"


def test_bad_simd_value_names_the_variable() -> None:
    env = {**os.environ, "TAILWNCS_SIMD": "avx9"}
    proc = subprocess.run([sys.executable, "-c", "import tailwncs"], env=env, capture_output=True, text=True)
    assert proc.returncode != 0
    assert "TAILWNCS_SIMD" in proc.stderr and "avx9" in proc.stderr and "InvalidInputError" in proc.stderr


@pytest.mark.skipif("avx512f" in _cpu_flags(), reason="this CPU has AVX-512")
def test_unavailable_path_is_refused() -> None:
    env = {**os.environ, "TAILWNCS_SIMD": "avx512"}
    proc = subprocess.run([sys.executable, "-c", "import tailwncs"], env=env, capture_output=True, text=True)
    assert proc.returncode != 0 and "the CPU lacks avx512" in proc.stderr


def test_the_forced_path_is_reported() -> None:
    """Under the environment this suite runs in, simd_paths() says what TAILWNCS_SIMD asked for."""
    asked = os.environ.get("TAILWNCS_SIMD", "").strip().lower() or "auto"
    assert tailwncs.simd_paths()["requested"] == asked
