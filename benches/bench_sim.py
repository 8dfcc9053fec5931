"""Throughput of the whole-horizon simulator ``tailwncs.simulate`` (the Rust core), in plant-slots
per second (one plant-slot = one system simulated for one slot: prediction, channel, scheduling,
reception, control, predictor update, plant step).

Parts:

(a) every Table I variant V1, V2, V3, V4, Full on ``Scenario.paper(6)``, 20 runs x 1000 slots;
(b) Rust vs the numpy reference simulator ``tailwncs.reference.simulate`` on M = 3, 2 runs x 200
    slots, both fed the same pre-drawn normals (``injected``), so both simulate the same slots;
(c) scaling in M in {10, 100, 1000, 10000} for Full and V1, horizons 1000, 1000, 200 and 40 slots,
    the number of runs of each point calibrated by a pilot run to take about 1.5 s;
(d) scaling in threads in {1, 2} on Full, M = 6, 100 runs x 1000 slots;
(e) ``--grid``: the paper's whole grid (5 variants x M in {3, 6, ..., 21} x 100 runs x 1000 slots =
    42 million nominal plant-slots), end to end. Off by default.
(f) ``--scale``: V1 and Full at M up to 10^4 systems x 100 runs, one process per point: wall time
    per plant-slot (linear in M x runs x K) and peak resident memory (O(M x runs)). Off by default.

Every scenario uses the nonlinear mountain car by default (``--plant``), on which no run diverges,
so every nominal plant-slot is simulated.

A run stops at the slot where a state leaves ``divergence_bound`` (1e6 in the paper's scenario), so
the plant-slots counted are the ones simulated: ``M * sum over runs of (diverged slot + 1, or the
horizon)``; the tables give nominal and simulated counts and the diverged runs. When the shipped RL
policies ``tail``/``classic`` are missing (``tailwncs train`` writes them), each variant runs its
scheduler and predictor with the LQR policy instead, and the tables say so. Wall times are
``time.perf_counter`` around ``tailwncs.simulate`` (so they include assembling the config arrays);
short points are repeated and the best repetition is kept.

Run: ``python benches/bench_sim.py [--quick] [--grid] [--scale] [--json PATH] [--skip a,b,...]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import tailwncs as tw
from _common import environment, table
from tailwncs.policy import shipped_policy_path
from tailwncs.sim import METHODS

VARIANTS = ("V1", "V2", "V3", "V4", "Full")


# ----------------------------------------------------------------------------------------------
# Helpers.
# ----------------------------------------------------------------------------------------------


def resolve(variant: str) -> tuple[Any, str]:
    """The method to simulate for ``variant`` and its policy; LQR when the shipped policy is missing."""
    m = METHODS[variant]
    if isinstance(m.policy, str) and m.policy in ("tail", "classic") and not shipped_policy_path(m.policy).exists():
        return {"scheduler": m.scheduler, "predictor": m.predictor, "policy": "lqr", "name": variant}, "lqr*"
    return variant, str(m.policy)


def simulated_slots(res: tw.Result, horizon: int) -> int:
    """Plant-slots simulated: runs stop at the slot where they diverge."""
    d = np.asarray(res.diverged_slot)
    return int(np.where(d >= 0, d + 1, horizon).sum()) * int(res.num_systems)


def measure(
    sim: Callable[..., tw.Result],
    scenario: tw.Scenario,
    method: Any,
    runs: int,
    horizon: int,
    *,
    seed: int = 0,
    threads: int = 0,
    injected: dict[str, np.ndarray] | None = None,
    repeat_below: float = 0.5,
    max_repeats: int = 5,
    budget: float = 2.0,
) -> dict[str, Any]:
    """Times ``sim``; repeats while a repetition is shorter than ``repeat_below`` s (best kept)."""
    kw: dict[str, Any] = {"threads": threads}
    if injected is not None:
        kw["injected"] = injected
    walls = []
    spent = 0.0
    res = None
    while True:
        t0 = time.perf_counter()
        res = sim(scenario, method, runs=runs, horizon=horizon, seed=seed, **kw)
        dt = time.perf_counter() - t0
        walls.append(dt)
        spent += dt
        if dt >= repeat_below or len(walls) >= max_repeats or spent + dt > budget:
            break
    wall = min(walls)
    m = scenario.num_systems
    simulated = simulated_slots(res, horizon)
    return {
        "M": m,
        "runs": runs,
        "horizon": horizon,
        "threads": threads,
        "wall_s": wall,
        "walls_s": walls,
        "nominal_plant_slots": runs * horizon * m,
        "simulated_plant_slots": simulated,
        "diverged_runs": int(np.sum(np.asarray(res.diverged_slot) >= 0)),
        "plant_slots_per_s": simulated / wall,
        "_result": res,
    }


def public(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if not k.startswith("_")}


def rate(x: float) -> str:
    if not math.isfinite(x):
        return "-"
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if x >= scale:
            return f"{x / scale:.3g} {unit}"
    return f"{x:.3g}"


def count(x: int) -> str:
    return f"{x:,}"


def secs(x: float) -> str:
    return f"{x:.3g} s" if x >= 0.1 else f"{x * 1e3:.3g} ms"


def method_label(method: Any) -> str:
    if isinstance(method, str):
        m = METHODS[method]
        return f"{m.scheduler}+{m.predictor}+{m.policy}"
    return f"{method['scheduler']}+{method['predictor']}+{method['policy']}"


# ----------------------------------------------------------------------------------------------
# Parts.
# ----------------------------------------------------------------------------------------------


def part_a(q: bool) -> list[dict[str, Any]]:
    runs, horizon = (4, 200) if q else (20, 1000)
    print(f"\n(a) variants, Scenario.paper(6), {runs} runs x {horizon} slots, threads = all", flush=True)
    sc = _paper(6)
    out = []
    for v in VARIANTS:
        method, pol = resolve(v)
        r = measure(tw.simulate, sc, method, runs, horizon)
        r.update(variant=v, method=method_label(method), policy=pol)
        out.append(r)
    rows = [
        [
            r["variant"],
            r["method"],
            secs(r["wall_s"]),
            count(r["nominal_plant_slots"]),
            count(r["simulated_plant_slots"]),
            f"{r['diverged_runs']}/{r['runs']}",
            rate(r["plant_slots_per_s"]),
        ]
        for r in out
    ]
    print(
        table(
            [
                "variant",
                "scheduler+predictor+policy",
                "wall",
                "nominal plant-slots",
                "simulated",
                "diverged runs",
                "plant-slots/s",
            ],
            rows,
            "llrrrrr",
        )
    )
    return out


def part_b(q: bool) -> list[dict[str, Any]] | str:
    runs, horizon = (1, 50) if q else (2, 200)
    print(
        f"\n(b) Rust vs numpy reference simulator, Scenario.paper(3), {runs} runs x {horizon} slots, "
        "same injected draws",
        flush=True,
    )
    try:
        import tailwncs.reference as ref
        from tailwncs.reference.sim import make_injected

        ref_sim = ref.simulate
    except Exception as e:  # the reference simulator may not be there yet
        msg = f"skipped: tailwncs.reference.simulate is not available ({type(e).__name__}: {e})"
        print(msg)
        return msg
    sc = _paper(3)
    inj = make_injected(sc, runs, horizon, 0)
    out = []
    for v in VARIANTS:
        method, pol = resolve(v)
        rr = measure(tw.simulate, sc, method, runs, horizon, injected=inj, threads=1, max_repeats=10)
        try:
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # overflow warnings of diverging runs
                rp = measure(ref_sim, sc, method, runs, horizon, injected=inj, repeat_below=0.0, max_repeats=1)
        except Exception as e:
            print(f"  {v}: reference failed: {type(e).__name__}: {e}")
            out.append({"variant": v, "policy": pol, "rust": public(rr), "reference": None, "error": str(e)})
            continue
        a, b = rr["_result"], rp["_result"]
        same = bool(
            np.array_equal(a.diverged_slot, b.diverged_slot)
            and np.array_equal(a.transmissions, b.transmissions)
            and np.array_equal(a.successes, b.successes)
            and np.allclose(a.total_cost, b.total_cost, rtol=1e-5, atol=1e-8, equal_nan=True)
        )
        out.append(
            {
                "variant": v,
                "method": method_label(method),
                "policy": pol,
                "rust": public(rr),
                "reference": public(rp),
                "ratio": rr["plant_slots_per_s"] / rp["plant_slots_per_s"],
                "agree": same,
            }
        )
    rows = []
    for r in out:
        if r.get("reference") is None:
            rows.append(
                [
                    r["variant"],
                    r["policy"],
                    secs(r["rust"]["wall_s"]),
                    "failed",
                    "-",
                    rate(r["rust"]["plant_slots_per_s"]),
                    "-",
                    "-",
                    "-",
                ]
            )
            continue
        rs, rp = r["rust"], r["reference"]
        rows.append(
            [
                r["variant"],
                r["policy"],
                secs(rs["wall_s"]),
                secs(rp["wall_s"]),
                count(rs["simulated_plant_slots"]),
                rate(rs["plant_slots_per_s"]),
                rate(rp["plant_slots_per_s"]),
                f"{r['ratio']:,.0f}x",
                "yes" if r["agree"] else "NO",
            ]
        )
    print(
        table(
            [
                "variant",
                "policy",
                "rust wall",
                "reference wall",
                "simulated plant-slots",
                "rust plant-slots/s",
                "reference plant-slots/s",
                "ratio (rust/ref)",
                "agree",
            ],
            rows,
            "llrrrrrrl",
        )
    )
    print(
        "Rust with threads = 1 (the reference is serial). 'agree': same diverged slots, transmissions and successes,\n"
        "and total cost (NaN for a diverged run) equal to rtol 1e-5."
    )
    return out


def calibrated(sc: tw.Scenario, method: Any, horizon: int, target: float, max_runs: int) -> dict[str, Any]:
    """A point whose run count is scaled from a pilot run so that it takes about ``target`` s."""
    pilot_runs = 1
    pilot = measure(tw.simulate, sc, method, pilot_runs, horizon, repeat_below=0.0, max_repeats=1)
    while pilot["wall_s"] < 0.05 * target and pilot_runs < max_runs:
        pilot_runs = min(max_runs, pilot_runs * 8)
        pilot = measure(tw.simulate, sc, method, pilot_runs, horizon, repeat_below=0.0, max_repeats=1)
    runs = int(min(max_runs, max(1, round(pilot_runs * target / max(pilot["wall_s"], 1e-6)))))
    if runs == pilot_runs:  # the pilot already is the point
        return pilot
    return measure(tw.simulate, sc, method, runs, horizon, repeat_below=0.3 * target, max_repeats=3, budget=3 * target)


def part_c(q: bool) -> list[dict[str, Any]]:
    sizes = (10, 100, 1000) if q else (10, 100, 1000, 10000)
    horizon = {10: 1000, 100: 1000, 1000: 200, 10000: 40}
    if q:
        horizon = {m: min(h, 100) for m, h in horizon.items()}
    target = 0.2 if q else 1.5
    print(f"\n(c) scaling in M, Full and V1, threads = all, runs calibrated to ~{target} s per point", flush=True)
    out = []
    for m in sizes:
        t0 = time.perf_counter()
        sc = _paper(m)
        build = time.perf_counter() - t0
        for v in ("Full", "V1"):
            method, pol = resolve(v)
            r = calibrated(sc, method, horizon[m], target, max_runs=1000)
            r.update(variant=v, policy=pol, scenario_build_s=build)
            out.append(r)
    rows = [
        [
            count(r["M"]),
            r["variant"],
            r["policy"],
            f"{r['runs']} x {r['horizon']}",
            secs(r["wall_s"]),
            count(r["simulated_plant_slots"]),
            f"{r['diverged_runs']}/{r['runs']}",
            rate(r["plant_slots_per_s"]),
        ]
        for r in out
    ]
    print(
        table(
            [
                "M",
                "variant",
                "policy",
                "runs x slots",
                "wall",
                "simulated plant-slots",
                "diverged runs",
                "plant-slots/s",
            ],
            rows,
            "rllrrrrr",
        )
    )
    print("wall = tailwncs.simulate end to end (config assembly included, Scenario.paper(M) construction not).")
    return out


def part_d(q: bool) -> list[dict[str, Any]]:
    runs, horizon = (10, 200) if q else (100, 1000)
    print(f"\n(d) scaling in threads, Full, Scenario.paper(6), {runs} runs x {horizon} slots", flush=True)
    sc = _paper(6)
    method, pol = resolve("Full")
    out = []
    for th in (1, 2):
        r = measure(tw.simulate, sc, method, runs, horizon, threads=th, repeat_below=1.0, max_repeats=5, budget=5.0)
        r.update(variant="Full", policy=pol)
        out.append(r)
    base = out[0]["wall_s"]
    rows = [
        [
            str(r["threads"]),
            r["policy"],
            secs(r["wall_s"]),
            count(r["simulated_plant_slots"]),
            f"{r['diverged_runs']}/{r['runs']}",
            rate(r["plant_slots_per_s"]),
            f"{base / r['wall_s']:.2f}x",
        ]
        for r in out
    ]
    print(
        table(
            ["threads", "policy", "wall", "simulated plant-slots", "diverged runs", "plant-slots/s", "speedup"],
            rows,
            "rlrrrrr",
        )
    )
    return out


def part_e(q: bool) -> dict[str, Any]:
    runs, horizon = (10, 100) if q else (100, 1000)
    sizes = list(range(3, 22, 3))
    print(
        f"\n(e) the paper's grid: {len(VARIANTS)} variants x M in {sizes} x {runs} runs x {horizon} slots", flush=True
    )
    cells = []
    t_start = time.perf_counter()
    for v in VARIANTS:
        method, pol = resolve(v)
        for m in sizes:
            sc = _paper(m)
            r = measure(tw.simulate, sc, method, runs, horizon, repeat_below=0.0, max_repeats=1)
            r.update(variant=v, policy=pol)
            cells.append(r)
            print(
                f"  {v:<4} M={m:<2} {secs(r['wall_s']):>9}  {rate(r['plant_slots_per_s'])} plant-slots/s  "
                f"diverged {r['diverged_runs']}/{runs}",
                flush=True,
            )
    total = time.perf_counter() - t_start
    nominal = sum(c["nominal_plant_slots"] for c in cells)
    simulated = sum(c["simulated_plant_slots"] for c in cells)
    rows = []
    for v in VARIANTS:
        cs = [c for c in cells if c["variant"] == v]
        w = sum(c["wall_s"] for c in cs)
        s = sum(c["simulated_plant_slots"] for c in cs)
        rows.append(
            [
                v,
                cs[0]["policy"],
                secs(w),
                count(sum(c["nominal_plant_slots"] for c in cs)),
                count(s),
                f"{sum(c['diverged_runs'] for c in cs)}/{runs * len(sizes)}",
                rate(s / w),
            ]
        )
    rows.append(
        [
            "total",
            "",
            secs(total),
            count(nominal),
            count(simulated),
            f"{sum(c['diverged_runs'] for c in cells)}/{runs * len(sizes) * len(VARIANTS)}",
            rate(simulated / total),
        ]
    )
    print(
        table(
            ["variant", "policy", "wall", "nominal plant-slots", "simulated", "diverged runs", "plant-slots/s"],
            rows,
            "llrrrrr",
        )
    )
    print(f"grid total wall time: {total:.1f} s (Scenario construction included)")
    return {
        "cells": [public(c) for c in cells],
        "total_wall_s": total,
        "nominal_plant_slots": nominal,
        "simulated_plant_slots": simulated,
    }


_SCALE_CHILD = r"""
import json, resource, sys, time
import tailwncs as tw
plant, variant, m, runs, horizon = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
sc = tw.Scenario.paper(m, system={"plant": plant})
tw.simulate(sc, variant, runs=1, horizon=2, seed=1)  # load policies, warm up
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
res = tw.simulate(sc, variant, runs=runs, horizon=horizon, seed=0)
wall = time.perf_counter() - t
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
diverged = int((res.diverged_slot >= 0).sum())
print(json.dumps({"wall_s": wall, "peak_extra_kib": after - before, "diverged_runs": diverged}))
"""


def part_f(q: bool) -> list[dict[str, Any]]:
    """Scale: M up to 10^4 systems x 100 runs for V1 and Full, each point in a fresh process so
    that its peak resident memory (the high-water mark above what the process held before the
    call) is its own. Time should grow linearly in M x runs x K (constant ns per plant-slot), and
    memory in M x runs (the per-run, per-system outputs; no trajectories are recorded)."""
    import subprocess

    points = (
        [(100, 10, 10), (1000, 10, 10), (1000, 20, 10), (1000, 10, 20)]
        if q
        else [(1000, 100, 10), (10000, 100, 10), (10000, 50, 10), (10000, 100, 20), (10000, 100, 40)]
    )
    print(f"\n(f) scale: V1 and Full, (M, runs, K) in {points}, one process per point", flush=True)
    rows, out = [], []
    for v in ("V1", "Full"):
        method, pol = resolve(v)
        if not isinstance(method, str):
            print(f"  {v}: shipped policy missing, skipped")
            continue
        for m, runs, horizon in points:
            proc = subprocess.run(
                [sys.executable, "-c", _SCALE_CHILD, PLANT, v, str(m), str(runs), str(horizon)],
                capture_output=True,
                text=True,
                check=True,
            )
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            ps = m * runs * horizon
            r.update(variant=v, m=m, runs=runs, horizon=horizon, plant_slots=ps)
            r["ns_per_plant_slot"] = 1e9 * r["wall_s"] / ps
            r["bytes_per_system_run"] = 1024.0 * r["peak_extra_kib"] / (m * runs)
            out.append(r)
            rows.append(
                [
                    v,
                    f"{m:,}",
                    str(runs),
                    str(horizon),
                    count(ps),
                    secs(r["wall_s"]),
                    f"{r['ns_per_plant_slot']:.0f}",
                    f"{r['peak_extra_kib'] / 1024:.1f}",
                    f"{r['bytes_per_system_run']:.0f}",
                    str(r["diverged_runs"]),
                ]
            )
            print(
                f"  {v:<4} M={m:<6} runs={runs:<4} K={horizon:<3} {secs(r['wall_s']):>9}  "
                f"{r['ns_per_plant_slot']:.0f} ns/plant-slot  peak +{r['peak_extra_kib'] / 1024:.1f} MiB",
                flush=True,
            )
    print(
        table(
            [
                "variant",
                "M",
                "runs",
                "K",
                "plant-slots",
                "wall",
                "ns/plant-slot",
                "peak MiB",
                "B/(system run)",
                "diverged",
            ],
            rows,
            "lrrrrrrrrr",
        )
    )
    return out


#: The plant of every scenario (``--plant``): the nonlinear mountain car (``Scenario.paper``'s
#: default), whose runs do not diverge (so every nominal plant-slot is simulated), or the
#: linearized plant of eq. 31 (docs/model.md "Plants").
PLANT = "mountain_car"


def _paper(m: int) -> tw.Scenario:
    return tw.Scenario.paper(m, system={"plant": PLANT})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="shrink every part for a smoke run")
    ap.add_argument("--grid", action="store_true", help="also time the paper's whole grid (part e; can take minutes)")
    ap.add_argument("--json", metavar="PATH", help="write all the numbers as JSON")
    ap.add_argument("--skip", default="", help="comma-separated parts to skip, e.g. 'b,c'")
    ap.add_argument(
        "--plant", choices=["linear", "mountain_car"], default="mountain_car", help="plant of every scenario"
    )
    ap.add_argument("--scale", action="store_true", help="also part f: M = 10^4 x 100 runs, time and peak memory")
    args = ap.parse_args(argv)
    global PLANT
    PLANT = args.plant
    print(f"plant: {PLANT}")
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}

    env = environment()
    print(
        f"tailwncs {tw.__version__}, numpy {np.__version__}, {os.cpu_count()} cpus, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    missing = [n for n, ok in env["policies"].items() if not ok]
    if missing:
        print(
            f"* shipped policies missing ({', '.join(missing)}): variants using them run their scheduler and predictor "
            f"with policy 'lqr' instead (policy column 'lqr*')."
        )
    t0 = time.perf_counter()
    results: dict[str, Any] = {"benchmark": "sim", "environment": env, "quick": args.quick}
    if "a" not in skip:
        results["a_variants"] = [public(r) for r in part_a(args.quick)]
    if "b" not in skip:
        results["b_rust_vs_reference"] = part_b(args.quick)
    if "c" not in skip:
        results["c_scaling_m"] = [public(r) for r in part_c(args.quick)]
    if "d" not in skip:
        results["d_scaling_threads"] = [public(r) for r in part_d(args.quick)]
    if args.grid and "e" not in skip:
        results["e_grid"] = part_e(args.quick)
    if args.scale and "f" not in skip:
        results["f_scale"] = part_f(args.quick)
    results["wall_s"] = time.perf_counter() - t0
    print(f"\nTook {results['wall_s']:.1f} s.")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    # The reference as a numpy user writes it: BLAS products and LAPACK solves (the tests use the
    # reference's CPU-independent forms, which are slower; see tailwncs/reference/_linalg.py).
    from tailwncs.reference._linalg import blas

    with blas():
        sys.exit(main())
