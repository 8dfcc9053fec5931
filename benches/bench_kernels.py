"""Every Rust kernel of ``tailwncs.kernels`` timed side by side with its numpy reference
(``tailwncs.reference``), on the paper's sizes: D = 2 state dimensions, N = 1 action, the complex
uplink channel F of 4 x 2, a GPR window of 10 observations, an ARIMA(1, 0, 1) window of 50, a
gain-fit window of 20 and M = 6 systems for the scheduler.

Two modes per kernel:

* ``single``: one call, per call;
* a batch of 10,000 items, per item. ``mmse``, ``gpr_predict`` and ``upsilon_gamma`` take a
  leading batch axis: the Rust batch is ONE call, the reference is the same function called with
  the same batched arrays (it loops in Python inside). The other kernels have no batch mode: both
  sides are a Python loop of calls. The reference batch is timed on a subset (at most 1,000 items,
  fewer for the slow kernels) and reported per item; the table says how many items were timed.

Times are ``time.perf_counter`` over repetitions, the best repetition reported (the median is in
the JSON). Run: ``python benches/bench_kernels.py [--quick] [--json PATH]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import tailwncs
import tailwncs.kernels as rust
import tailwncs.reference as ref
from _common import environment, table

# ----------------------------------------------------------------------------------------------
# The paper's inputs.
# ----------------------------------------------------------------------------------------------

A = np.array([[1.0075, 1.0], [0.0075, 1.0]])  # mountain car, eq. (31), alpha b = 0.0075
B = np.array([[1.0], [1.0]])
Q = np.eye(2)
R = np.array([[1.0]])
W = 0.02 * np.eye(2)
ZETA = 0.1
N0 = 1.0
P_MW = 10 ** (28.2 / 10)  # 28.2 dBm
GPR = {"h": 1.0, "l": 1.0, "s": 50.0, "noise": 0.01}  # Scenario defaults
GPR_WINDOW = 10
ARIMA_WINDOW = 50
ARIMA_ORDER = (1, 0, 1)
GAIN_WINDOW = 20
M_SCHED = 6
BATCHED = ("mmse", "gpr_predict", "upsilon_gamma")


def spd(rng: np.random.Generator, n: int, eps: float = 0.1) -> np.ndarray:
    """n random 2 x 2 symmetric positive definite matrices L L^T + eps I."""
    L = rng.standard_normal((n, 2, 2))
    S = L @ L.transpose(0, 2, 1) + eps * np.eye(2)
    return 0.5 * (S + S.transpose(0, 2, 1))


def ar_series(rng: np.random.Generator, n: int, length: int) -> np.ndarray:
    """n ARMA(1, 1) series z_t = 0.05 + 0.8 z_{t-1} + e_t + 0.3 e_{t-1}."""
    e = rng.standard_normal((n, length + 1)) * 0.1
    z = np.zeros((n, length + 1))
    for t in range(1, length + 1):
        z[:, t] = 0.05 + 0.8 * z[:, t - 1] + e[:, t] + 0.3 * e[:, t - 1]
    return z[:, 1:]


@dataclass
class Inputs:
    """Per-item inputs of every kernel, ``n`` items each (index 0 is the single-call input)."""

    n: int

    def __post_init__(self) -> None:
        n = self.n
        rng = np.random.default_rng(20240611)
        # Channel: F = [Omega Re H; Omega Im H], 4 x 2, from the kernel itself (Omega = I).
        z = rng.standard_normal((n, 8))
        self.F = np.stack([rust.channel_from_normals("complex", z[i], np.eye(2))[0] for i in range(n)])
        self.S = spd(rng, n)
        self.p = np.full(n, P_MW)
        # GPR: the last 10 receptions of a system scheduled every M = 6 slots, query at the next slot.
        k0 = rng.integers(100, 1000, size=n).astype(float)
        self.t_obs = k0[:, None] + 6.0 * np.arange(GPR_WINDOW)[None, :]
        self.t_query = k0 + 6.0 * GPR_WINDOW
        phase = rng.uniform(0, 2 * np.pi, size=(n, 1, 2))
        self.y_obs = np.sin(2 * np.pi * self.t_obs[:, :, None] / 50.0 + phase) + 0.05 * rng.standard_normal(
            (n, GPR_WINDOW, 2)
        )
        # Control: LQR gain, closed loop, Lyapunov Z, noisy history for the gain fit.
        self.K = rust.lqr_gain(A, B, Q, R)
        self.Ac = A - B @ self.K
        self.Qz = Q + self.K.T @ R @ self.K
        self.Z = rust.dlyap(self.Ac, self.Qz)
        self.X = rng.standard_normal((n, GAIN_WINDOW, 2))
        self.U = -self.X @ self.K.T + 0.05 * rng.standard_normal((n, GAIN_WINDOW, 1))
        self.x_hat = rng.standard_normal((n, 2))
        self.Psi = spd(rng, n, eps=0.05)
        self.V = spd(rng, n, eps=0.01) * 0.1
        # ARIMA(1, 0, 1) windows of 50 and their fitted parameters.
        self.y_arima = ar_series(rng, n, ARIMA_WINDOW)
        self.arima_params = rust.arima_fit(self.y_arima[0], ARIMA_ORDER)
        # Scheduler, M = 6: queues (Q_B, Q_P, Q_C), AoI, normalized power, eligibility, G_l.
        self.queues = rng.uniform(0, 50, size=(n, M_SCHED, 3))
        self.beta = rng.integers(1, 12, size=(n, M_SCHED)).astype(float)
        self.p_hat = rng.uniform(0.2, 1.0, size=(n, M_SCHED))
        self.eligible = rng.random((n, M_SCHED)) < 0.8
        self.gl = rng.uniform(0, 1, size=(n, M_SCHED))


# ----------------------------------------------------------------------------------------------
# Kernels: each maps (module, inputs, item range) to a thunk.
# ----------------------------------------------------------------------------------------------


def _loop(fn: Callable[[int], Any], lo: int, hi: int) -> Callable[[], Any]:
    def run() -> Any:
        out = None
        for i in range(lo, hi):
            out = fn(i)
        return out

    return run


def k_mmse(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    if hi is None:
        return lambda: mod.mmse(x.F[lo], x.S[lo], float(x.p[lo]), N0)
    F, S, p = x.F[lo:hi], x.S[lo:hi], x.p[lo:hi]
    return lambda: mod.mmse(F, S, p, N0)


def k_periodic(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    h, l_, s = GPR["h"], GPR["l"], GPR["s"]

    def one(i: int) -> Any:
        return mod.periodic_kernel(x.t_obs[i], x.t_obs[i], h, l_, s)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_gpr_predict(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    hyp = (GPR["h"], GPR["l"], GPR["s"], GPR["noise"])
    if hi is None:
        return lambda: mod.gpr_predict(x.t_obs[lo], x.y_obs[lo], float(x.t_query[lo]), *hyp)
    t, y, tq = x.t_obs[lo:hi], x.y_obs[lo:hi], x.t_query[lo:hi]
    return lambda: mod.gpr_predict(t, y, tq, *hyp)


def k_gpr_lml(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    hyp = (GPR["h"], GPR["l"], GPR["s"], GPR["noise"])

    def one(i: int) -> Any:
        return mod.gpr_log_marginal_likelihood(x.t_obs[i], x.y_obs[i, :, 0], *hyp)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_gpr_fit_ml(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    """The authors' per-slot refit: constant x RBF on 5 equispaced slots, 9 restarts."""
    starts = np.random.default_rng(7).random((9, 2))

    def one(i: int) -> Any:
        return mod.gpr_fit_ml(
            np.arange(5.0) + 100.0, x.y_obs[i, :5, 0], "rbf", 1.0, 1.0, 1.0, 1e-10, (1e-5, 1e5), (1e-2, 1e2), starts
        )

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_dare(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.dare(A, B, Q, R)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_lqr(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.lqr_gain(A, B, Q, R)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_dlyap(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.dlyap(x.Ac, x.Qz)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_fit_gain(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.fit_gain(x.X[i], x.U[i])

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_upsilon_gamma(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    if hi is None:
        return lambda: mod.upsilon_gamma(A, B, x.K, x.Z, x.x_hat[lo], x.Psi[lo], x.V[lo], W, ZETA)
    xh, Psi, V = x.x_hat[lo:hi], x.Psi[lo:hi], x.V[lo:hi]
    return lambda: mod.upsilon_gamma(A, B, x.K, x.Z, xh, Psi, V, W, ZETA)


def k_arima_fit(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.arima_fit(x.y_arima[i], ARIMA_ORDER)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_arima_forecast(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.arima_forecast(x.y_arima[i], ARIMA_ORDER, x.arima_params)

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


def k_control_aware(mod: Any, x: Inputs, lo: int, hi: int | None) -> Callable[[], Any]:
    def one(i: int) -> Any:
        return mod.control_aware_step(x.queues[i], x.beta[i], x.p_hat[i], x.eligible[i], x.gl[i])

    return (lambda: one(lo)) if hi is None else _loop(one, lo, hi)


# name -> (thunk maker, what the item is)
KERNELS: dict[str, tuple[Callable[..., Callable[[], Any]], str]] = {
    "mmse": (k_mmse, "F 4x2, S 2x2"),
    "periodic_kernel": (k_periodic, "10x10 matrix"),
    "gpr_predict": (k_gpr_predict, "window 10, D=2"),
    "gpr_log_marginal_likelihood": (k_gpr_lml, "window 10"),
    "gpr_fit_ml": (k_gpr_fit_ml, "rbf, 5 points, 1 + 9 starts"),
    "dare": (k_dare, "D=2, N=1"),
    "lqr_gain": (k_lqr, "D=2, N=1"),
    "dlyap": (k_dlyap, "2x2"),
    "fit_gain": (k_fit_gain, "window 20"),
    "upsilon_gamma": (k_upsilon_gamma, "D=2, N=1"),
    "arima_fit": (k_arima_fit, "(1,0,1), window 50"),
    "arima_forecast": (k_arima_forecast, "(1,0,1), window 50, params given"),
    "control_aware_step": (k_control_aware, "M=6"),
}


# ----------------------------------------------------------------------------------------------
# Timing.
# ----------------------------------------------------------------------------------------------


@dataclass
class Timing:
    best: float  # seconds per item, best repetition
    median: float  # seconds per item, median repetition
    items: int  # items per timed repetition
    loops: int  # thunk calls per repetition
    repeats: int


def time_thunk(thunk: Callable[[], Any], items: int, repeats: int, min_time: float) -> Timing:
    """Calls ``thunk`` (which processes ``items`` items) in repetitions of at least ``min_time`` s."""
    thunk()  # warm-up
    loops = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(loops):
            thunk()
        dt = time.perf_counter() - t0
        if dt >= min_time or loops >= 1_000_000:
            break
        loops = max(loops * 2, int(loops * min_time / max(dt, 1e-9) * 1.2))
    samples = [dt]
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(loops):
            thunk()
        samples.append(time.perf_counter() - t0)
    per = [s / (loops * items) for s in samples]
    return Timing(min(per), statistics.median(per), items, loops, repeats)


def _flat(out: Any) -> np.ndarray:
    if isinstance(out, tuple | list):
        return np.concatenate([_flat(o) for o in out]) if out else np.zeros(0)
    return np.atleast_1d(np.asarray(out, dtype=np.float64)).ravel()


def agree(a: Any, b: Any) -> bool:
    fa, fb = _flat(a), _flat(b)
    return fa.shape == fb.shape and bool(np.allclose(fa, fb, rtol=1e-6, atol=1e-9, equal_nan=True))


def fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "-"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6), ("ns", 1e-9)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s / 1e-9:.3g} ns"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="smoke run: batch of 1,000, fewer repetitions")
    ap.add_argument("--json", metavar="PATH", help="write the numbers as JSON")
    ap.add_argument("--batch", type=int, default=None, help="batch size (default 10,000; 1,000 with --quick)")
    ap.add_argument("--ref-subset", type=int, default=None, help="most reference batch items timed (default 1,000)")
    ap.add_argument("--ref-budget", type=float, default=None, help="seconds a reference batch repetition may take")
    ap.add_argument("--repeats", type=int, default=None, help="repetitions per measurement (default 7; 3 quick)")
    ap.add_argument("--only", nargs="*", metavar="KERNEL", help="time only these kernels")
    args = ap.parse_args(argv)

    batch = args.batch or (1_000 if args.quick else 10_000)
    subset_max = args.ref_subset or (100 if args.quick else 1_000)
    budget = args.ref_budget or (0.1 if args.quick else 0.6)
    repeats = args.repeats or (3 if args.quick else 7)
    ref_repeats = max(2, repeats // 2)
    min_time = 0.01 if args.quick else 0.05
    names = args.only or list(KERNELS)
    for n in names:
        if n not in KERNELS:
            ap.error(f"unknown kernel {n!r}; expected some of {', '.join(KERNELS)}")

    t_start = time.perf_counter()
    x = Inputs(batch)
    print(
        f"tailwncs {tailwncs.__version__}, numpy {np.__version__}, {os.cpu_count()} cpus, "
        f"load average {os.getloadavg()[0]:.2f}; batch {batch:,}, "
        f"best of {repeats} (reference batch: best of {ref_repeats})",
        flush=True,
    )
    rows: list[dict[str, Any]] = []
    for name in names:
        make, what = KERNELS[name]
        # Single call.
        out_r = make(rust, x, 0, None)()
        out_p = make(ref, x, 0, None)()
        ok = agree(out_r, out_p)
        tr = time_thunk(make(rust, x, 0, None), 1, repeats, min_time)
        tp = time_thunk(make(ref, x, 0, None), 1, ref_repeats, min_time)
        rows.append(row(name, what, "single", tr, tp, 1, 1, ok, ""))
        # Batch of `batch` items: one call for the batched kernels, a Python loop otherwise.
        batched = name in BATCHED
        mode = f"batch {batch:,} ({'1 call' if batched else 'loop'})"
        tr_b = time_thunk(make(rust, x, 0, batch), batch, repeats, 0.0 if batch >= 1000 else min_time)
        n_ref = int(min(subset_max, batch, max(20, budget / max(tp.best, 1e-9))))
        tp_b = time_thunk(make(ref, x, 0, n_ref), n_ref, ref_repeats, 0.0)
        # Batched: all n_ref outputs compared; a loop returns (and so compares) its last item's output.
        ok_b = agree(make(rust, x, 0, n_ref)(), make(ref, x, 0, n_ref)())
        note = f"ref: {n_ref:,} of {batch:,} items timed" if n_ref < batch else ""
        rows.append(row(name, what, mode, tr_b, tp_b, batch, n_ref, ok_b, note))
        print(
            f"  {name:<28} single {fmt_time(tr.best):>9} vs {fmt_time(tp.best):>9}   "
            f"batch {fmt_time(tr_b.best):>9} vs {fmt_time(tp_b.best):>9}",
            flush=True,
        )

    headers = ["kernel", "mode", "rust per item", "reference per item", "ratio (ref/rust)", "agree", "note"]
    cells = [
        [
            r["kernel"],
            r["mode"],
            fmt_time(r["rust_best_s"]),
            fmt_time(r["reference_best_s"]),
            f"{r['ratio']:,.1f}x",
            "yes" if r["agree"] else "NO",
            r["note"],
        ]
        for r in rows
    ]
    print()
    print(table(headers, cells, "llrrrll"))
    wall = time.perf_counter() - t_start
    print(
        "\nper item = best of the repetitions; 'agree': Rust and reference outputs match (rtol 1e-6, atol 1e-9). "
        f"Took {wall:.1f} s."
    )
    if args.json:
        payload = {
            "benchmark": "kernels",
            "environment": environment(),
            "settings": {"batch": batch, "repeats": repeats, "ref_repeats": ref_repeats, "quick": args.quick},
            "inputs": {
                "D": 2,
                "N": 1,
                "F": "4x2 complex",
                "gpr_window": GPR_WINDOW,
                "arima_window": ARIMA_WINDOW,
                "arima_order": ARIMA_ORDER,
                "gain_window": GAIN_WINDOW,
                "M_scheduler": M_SCHED,
                "gpr": GPR,
            },
            "rows": rows,
            "wall_s": wall,
        }
        with open(args.json, "w") as fh:
            json.dump(payload, fh, indent=1)
        print(f"wrote {args.json}")
    return 0


def row(
    name: str, what: str, mode: str, tr: Timing, tp: Timing, items: int, ref_items: int, ok: bool, note: str
) -> dict[str, Any]:
    return {
        "kernel": name,
        "item": what,
        "mode": mode,
        "items": items,
        "rust_best_s": tr.best,
        "rust_median_s": tr.median,
        "rust_loops": tr.loops,
        "reference_best_s": tp.best,
        "reference_median_s": tp.median,
        "reference_items_timed": ref_items,
        "reference_loops": tp.loops,
        "ratio": tp.best / tr.best,
        "agree": ok,
        "note": note,
    }


if __name__ == "__main__":
    # The reference as a numpy user writes it: BLAS products and LAPACK solves (the tests use the
    # reference's CPU-independent forms, which are slower; see tailwncs/reference/_linalg.py).
    from tailwncs.reference._linalg import blas

    with blas():
        sys.exit(main())
