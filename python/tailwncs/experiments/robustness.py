"""Robustness over a family of fleets (issue 30, items 4 and 5): which design holds on fleets no
choice saw.

Fleets are drawn from a :class:`tailwncs.family.Family` (the shipped one by default: 2 to 5
mountain-car classes of their own gravity, noise and path loss, M 6 to 32, C 1 or 2, correlated
fading). Two disjoint draws: the **training** fleets (draw seed :data:`TRAIN_DRAW_SEED`) and the
**held-out** fleets (draw seed :data:`HELD_OUT_DRAW_SEED`). The paper's setting (identical mountain
cars, C = 1, i.i.d. fading) at :data:`PAPER_M` joins both as fleets of the family. On every point
(a fleet at its M and C) every candidate design (every scheduler x :data:`PREDICTORS` x the
shipped policies' roles {tail, aware}) runs; the loss-aware rules (docs/model.md decision 30) on
the drawn fleets, the paper's rules on the paper's points.

What is chosen, and on what:

- **CoDesign (robust)**: the fixed design of least worst ratio to the per-point best over the
  training points, on the choice seed's runs. A design diverged at a point has ratio +inf there.
- **best hand rule** and **learned**: the same choice restricted to the hand-written schedulers,
  and to the learned scheduler's designs.
- **per-fleet design**: what ``tailwncs design`` recommends for one point, i.e. the cheapest
  design at that held-out point on the choice seed's runs (the user's fleet is known in advance;
  its report runs are not).

Everything is reported on the held-out points and on the paper's, on the report seed's runs,
which no choice saw: per design its worst and median ratio to the per-point best, the point
that decides the worst, and its diverged runs. V1, V1+A and the preset CoDesign are reported
beside them. The grids are sweeps (:mod:`.sweep`) on resumable Parquet stores (``store-choice``:
training and held-out points on the choice seed; ``store``: held-out and paper points on the
report seed), local or on Ray; the drawn fleets are fleet files in ``fleets/``.
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..family import Family, FleetDraw
from ..policy import GATE_LOAD, GATED, gated_role
from ..sim import METHODS, SCHEDULERS
from .leaderboard import _key, _write_csv, board_rows, design
from .sweep import sweep

#: The draw seeds of the training and the held-out fleets (fixed: the held-out draw is seen by no choice).
TRAIN_DRAW_SEED = 1
HELD_OUT_DRAW_SEED = 2
#: Fleets per draw, and what ``--quick`` keeps.
FLEETS = 12
QUICK_FLEETS = 2
#: The paper setting's points (identical mountain cars, C = 1), and what ``--quick`` keeps.
PAPER_M = (3, 6, 12, 21)
QUICK_PAPER_M = (6,)
#: The candidates' predictors: holding the last reception, the linearized rollout and the plant's
#: own map (the residual GP costs most and is the leaderboard's; ``--quick`` keeps the two models
#: and V1's holding design).
PREDICTORS = ("none", "kalman", "ekf")
QUICK_PREDICTORS = ("kalman", "ekf")
POLICIES = ("tail", "aware")
#: The loads L among which the choice seed chooses the ``gated`` role's ``gate_load`` (0: always
#: ``aware``); the role's rows are its tail or aware design's, not simulated again (:func:`gated_rows`).
GATE_LOADS = tuple(range(9))
#: Runs per point: the choice seed's and the report seed's, and ``--quick``'s.
CHOICE_RUNS = 8
REPORT_RUNS = 20
QUICK_RUNS = 4
#: The shipped scorer trained on the shipped family's training draw (``tailwncs train-scheduler
#: --family``), run beside the shipped ``learned`` one.
FAMILY_SCORER = "scheduler_family"
#: A reported design within this ratio of the per-point best everywhere "holds" (issue 30's bound).
WITHIN = 1.10
#: The row's point: a fleet at its M and C.
Point = tuple[str, int, int]


@dataclass(frozen=True)
class Grid:
    """What one robustness run covers."""

    train: tuple[FleetDraw, ...]
    held_out: tuple[FleetDraw, ...]
    paper_m: tuple[int, ...]
    designs: tuple[str, ...]


def candidates(predictors: Sequence[str] = PREDICTORS) -> tuple[str, ...]:
    """Every scheduler x ``predictors`` x {tail, aware}, and V1's design if its holding predictor is not among them."""
    out = [design(*d) for d in itertools.product(SCHEDULERS, predictors, POLICIES)]
    v1 = design("round_robin", "none", "tail")
    return tuple(out if v1 in out else [*out, v1])


def grid(family: Family, quick: bool = False, fleets: int | None = None, designs: Sequence[str] | None = None) -> Grid:
    """The training and held-out draws of ``family`` (``fleets`` each, default :data:`FLEETS`, or
    :data:`QUICK_FLEETS`), the paper's points and the candidates (``designs``, default :func:`candidates`)."""
    n = fleets if fleets is not None else QUICK_FLEETS if quick else FLEETS
    return Grid(
        tuple(family.draw(TRAIN_DRAW_SEED, n)),
        tuple(family.draw(HELD_OUT_DRAW_SEED, n)),
        QUICK_PAPER_M if quick else PAPER_M,
        tuple(designs) if designs is not None else candidates(QUICK_PREDICTORS if quick else PREDICTORS),
    )


def _fleet_file(out: Path, draw_seed: int, d: FleetDraw) -> str:
    path = out / "fleets" / f"fleet_d{draw_seed}_{d.index}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists():
        d.to_toml(path)
    return str(path.resolve())


def spec(points: list[dict[str, Any]], designs: Sequence[str], runs: int, horizon: int, seed: int) -> dict[str, Any]:
    """The points (dicts of fleet, num_systems, channels, fading_rho, loss_aware) as one sweep of
    ``designs``, one chunk of ``runs`` per point and design."""
    keys = ("fleet", "num_systems", "channels", "fading_rho", "loss_aware")
    return {
        "base": "paper",
        "methods": list(designs),
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "zip": {k: [p[k] for p in points] for k in keys},
    }


def drawn_points(out: Path, draw_seed: int, draws: Sequence[FleetDraw]) -> list[dict[str, Any]]:
    """Each drawn fleet as a point of the sweep (its fleet file written into ``out/fleets``)."""
    return [
        {
            "fleet": _fleet_file(out, draw_seed, d),
            "num_systems": d.num_systems,
            "channels": d.channels,
            "fading_rho": d.fading_rho,
            "loss_aware": True,
        }
        for d in draws
    ]


def paper_points(ms: Sequence[int]) -> list[dict[str, Any]]:
    """The paper's setting at each M: identical mountain cars, C = 1, i.i.d. fading, the paper's rules."""
    return [
        {"fleet": "mountain_car", "num_systems": m, "channels": 1, "fading_rho": 0.0, "loss_aware": False} for m in ms
    ]


def point(r: dict[str, Any]) -> Point:
    """A row's point; rows of one fleet (``tailwncs design``'s) may leave the fleet out."""
    return (r.get("fleet", ""), int(r["num_systems"]), int(r["channels"]))


def by_point(rows: Sequence[dict[str, Any]]) -> dict[Point, dict[tuple[str, str, str], dict[str, Any]]]:
    out: dict[Point, dict[tuple[str, str, str], dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(point(r), {})[_key(r)] = r
    return out


def ratios(rows: Sequence[dict[str, Any]]) -> dict[tuple[str, str, str], dict[Point, float]]:
    """Per design, per point: its total cost over the lowest of any design there (+inf where it
    diverged in any run or has no finite cost; NaN where no design has a finite cost)."""
    out: dict[tuple[str, str, str], dict[Point, float]] = {}
    for p, here in by_point(rows).items():
        finite = [r["total_cost"] for r in here.values() if math.isfinite(r["total_cost"]) and r["diverged_runs"] == 0]
        best = min(finite) if finite else math.nan
        for key, r in here.items():
            ok = math.isfinite(r["total_cost"]) and r["diverged_runs"] == 0
            out.setdefault(key, {})[p] = (r["total_cost"] / best if ok else math.inf) if best > 0 else math.nan
    return out


def least_worst(rows: Sequence[dict[str, Any]], allowed: Any = None) -> tuple[tuple[str, str, str], float]:
    """The design (among ``allowed(key)``, default every one) of least worst ratio to the per-point
    best over every point of ``rows`` (points where nothing holds are left out), and that ratio;
    ties to the lower median ratio, then to a plain policy role over ``gated`` (which may equal it
    at every point), then the name."""
    worst, _, key = _least_worst_rank(rows, allowed)
    return key, worst


def _least_worst_rank(rows: Sequence[dict[str, Any]], allowed: Any = None) -> tuple[float, float, tuple[str, str, str]]:
    """:func:`least_worst`'s choice as (worst ratio, median ratio, design)."""
    best: tuple[float, float, bool, tuple[str, str, str]] | None = None
    for key, per in ratios(rows).items():
        if allowed is not None and not allowed(key):
            continue
        vals = [v for v in per.values() if not math.isnan(v)]
        if not vals:
            continue
        rank = (max(vals), statistics.median(vals), key[2] == GATED, key)
        if best is None or rank < best:
            best = rank
    if best is None:
        raise ValueError("no design has a finite cost at any point")
    return best[0], best[1], best[3]


def gated_rows(rows: Sequence[dict[str, Any]], gate_load: float = GATE_LOAD) -> list[dict[str, Any]]:
    """The rows of every design under the ``gated`` policy role at ``gate_load``: at each point the
    row of the role it plays there (``tail`` at M <= ``gate_load`` C, else ``aware``;
    :func:`tailwncs.policy.gated_role`) with the policy ``gated``. The gated design builds that
    role's configuration, so its runs are that row's (a test checks it): nothing is simulated again."""
    return [
        {**r, "policy": GATED}
        for r in rows
        if r["policy"] == gated_role(int(r["num_systems"]), int(r["channels"]), gate_load)
    ]


def gate_choice(rows: Sequence[dict[str, Any]], loads: Sequence[float] = GATE_LOADS) -> list[dict[str, Any]]:
    """For each load L of ``loads``, the gated design of least worst ratio to the per-point best over
    ``rows`` (:func:`least_worst` among the gated designs at L), its worst and median ratio; the
    rows are ranked (worst, median, L): the first is the choice."""
    out = []
    for load in loads:
        worst, median, key = _least_worst_rank([*rows, *gated_rows(rows, load)], lambda k: k[2] == GATED)
        out.append({"gate_load": load, "design": design(*key), "worst": worst, "median": median})
    return sorted(out, key=lambda r: (r["worst"], r["median"], r["gate_load"]))


def per_point_choice(choice: Sequence[dict[str, Any]]) -> dict[Point, tuple[str, str, str]]:
    """At each point, the cheapest design that held in every run (what ``tailwncs design`` recommends there)."""
    out = {}
    for p, here in by_point(choice).items():
        ok = [r for r in here.values() if math.isfinite(r["total_cost"]) and r["diverged_runs"] == 0]
        if ok:
            out[p] = _key(min(ok, key=lambda r: (r["total_cost"], _key(r))))
    return out


def summarize(report: Sequence[dict[str, Any]], picks: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per reported design: ``picks`` maps its label to a design key, or to a dict point ->
    key (a per-point procedure). Worst and median ratio to the per-point best, the point deciding
    the worst, the points within :data:`WITHIN`, its diverged runs, and the points where it
    diverged while some candidate held."""
    table = ratios(report)
    here = by_point(report)
    out = []
    for label, pick in picks.items():
        vals: list[tuple[float, Point]] = []
        diverged = diverged_where_held = 0
        for p in sorted(here, key=_point_order):
            key = pick.get(p) if isinstance(pick, dict) else pick
            if key is None or key not in here[p]:
                continue
            r = here[p][key]
            diverged += int(r["diverged_runs"])
            ratio = table[key][p]
            if math.isnan(ratio):
                continue
            if math.isinf(ratio):
                diverged_where_held += 1
            vals.append((ratio, p))
        worst = max(vals) if vals else (math.nan, ("", 0, 0))
        out.append(
            {
                "design": label,
                "components": "per point" if isinstance(pick, dict) else design(*pick),
                "worst": worst[0],
                "worst_at": worst[1],
                "median": statistics.median(v for v, _ in vals) if vals else math.nan,
                "within": sum(v <= WITHIN for v, _ in vals),
                "points": len(vals),
                "diverged_runs": diverged,
                "diverged_where_held": diverged_where_held,
            }
        )
    return out


def _point_order(p: Point) -> tuple[int, str, int, int, int]:
    # Drawn fleets by draw seed and index (fleet_d2_10 after fleet_d2_9), then the paper's points.
    stem = Path(p[0]).stem
    head, _, index = stem.rpartition("_")
    if p[0] == "mountain_car" or not index.isdigit():
        return (1, stem, 0, p[1], p[2])
    return (0, head, int(index), p[1], p[2])


def point_name(p: Point) -> str:
    name = "paper" if p[0] == "mountain_car" else Path(p[0]).stem.removeprefix("fleet_")
    return f"{name}, M = {p[1]}, C = {p[2]}"


@dataclass(frozen=True)
class Result:
    """A robustness run: its rows, what was chosen, and the summaries."""

    family: Family
    grid: Grid
    choice: list[dict[str, Any]]
    report: list[dict[str, Any]]
    choice_seed: int
    seed: int
    picks: dict[str, Any]
    held_out: list[dict[str, Any]]
    paper: list[dict[str, Any]]
    #: :func:`gate_choice` on the training points of the choice seed.
    gates: list[dict[str, Any]]


def robustness(
    out: Path,
    family: Family | None = None,
    quick: bool = False,
    seed: int = 2,
    choice_seed: int = 1,
    runs: int | None = None,
    choice_runs: int | None = None,
    horizon: int = 1000,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    fleets: int | None = None,
    designs: Sequence[str] | None = None,
    scorers: Sequence[str | Path] | None = None,
) -> Result:
    """The robustness grid (module docs) on the stores in ``out`` (resumed), chosen on
    ``choice_seed`` and reported on ``seed``; writes ``robustness_choice.csv``,
    ``robustness.csv`` (one row per point and design) and ``robustness_summary.csv``. ``fleets``
    and ``designs`` narrow the grid (:func:`grid`). Each of ``scorers`` (scorer files of
    ``tailwncs train-scheduler``) joins as a further learned scheduler, named by its file's stem,
    with every predictor and policy of the grid; by default the shipped family-trained scorer
    (:data:`FAMILY_SCORER`)."""
    from ..errors import InvalidInputError
    from .executors import session

    if seed == choice_seed:
        raise InvalidInputError(f"invalid `seed`: expected a report seed other than the choice seed {choice_seed}")
    family = family or Family.shipped()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    g = grid(family, quick, fleets, designs)
    if scorers is None:
        from ..policy import shipped_policy_path

        scorers = [shipped_policy_path(FAMILY_SCORER)]
    named = {str(Path(s).resolve()): Path(s).stem for s in scorers}
    clash = sorted(set(named.values()) & set(SCHEDULERS))
    if clash or len(set(named.values())) < len(named):
        raise InvalidInputError(
            "invalid `scorers`: expected file names other than the schedulers' and each other's, "
            f"got {sorted(named.values())}"
        )
    preds = sorted({d.split("+")[1] for d in g.designs})
    extra = tuple(f"{path}+{p}+{q}" for path in named for p in preds for q in POLICIES)
    g = Grid(g.train, g.held_out, g.paper_m, g.designs + extra)
    train = drawn_points(out, TRAIN_DRAW_SEED, g.train)
    held = drawn_points(out, HELD_OUT_DRAW_SEED, g.held_out)
    paper = paper_points(g.paper_m)
    runs = runs or (QUICK_RUNS if quick else REPORT_RUNS)
    choice_runs = choice_runs or (QUICK_RUNS if quick else CHOICE_RUNS)
    with session(executor, address):
        choice_table = sweep(
            spec(train + held + paper, g.designs, choice_runs, horizon, choice_seed),
            out / "store-choice", executor, address, progress=progress,
        )  # fmt: skip
        report_table = sweep(
            spec(held + paper, g.designs, runs, horizon, seed), out / "store", executor, address, progress=progress
        )
    # A scorer file's designs carry its name, not its path.
    choice = [{**r, "scheduler": named.get(r["scheduler"], r["scheduler"])} for r in
              board_rows(choice_table, g.designs, horizon, choice_seed)]  # fmt: skip
    report = [{**r, "scheduler": named.get(r["scheduler"], r["scheduler"])} for r in
              board_rows(report_table, g.designs, horizon, seed)]  # fmt: skip
    train_keys = {(p["fleet"], p["num_systems"], p["channels"]) for p in train + paper}
    held_keys = {(p["fleet"], p["num_systems"], p["channels"]) for p in held}
    gates = gate_choice([r for r in choice if point(r) in train_keys])
    simulated = choice
    # The gated role at the shipped gate load (the one `CoDesign` and `Scenario` default to).
    choice = [*choice, *gated_rows(choice)]
    report = [*report, *gated_rows(report)]
    _write_csv(out / "robustness_choice.csv", choice)
    _write_csv(out / "robustness.csv", report)
    _write_csv(out / "robustness_gate.csv", gates, ["gate_load", "design", "worst", "median"])
    training_rows = [r for r in choice if point(r) in train_keys]
    robust, _ = least_worst(training_rows)
    cd = METHODS["CoDesign"]
    picks: dict[str, Any] = {
        "V1": ("round_robin", "none", "tail"),
        "V1+A": ("round_robin", "kalman", "aware"),
        "CoDesign (preset)": (cd.scheduler, cd.predictor, cd.policy),
        "robust choice": robust,
    }
    hand = set(SCHEDULERS) - {"learned"}
    rules: list[tuple[str, Any]] = [
        ("best hand rule", lambda k: k[0] in hand),
        ("learned (its best)", lambda k: k[0] == "learned"),
    ]
    rules += [(f"{stem} (its best)", lambda k, s=stem: k[0] == s) for stem in named.values()]
    for label, allowed in rules:
        if any(allowed(_key(r)) for r in training_rows):
            picks[label] = least_worst(training_rows, allowed)[0]
    picks["per-fleet design"] = per_point_choice(simulated)
    held_rows = [r for r in report if point(r) in held_keys]
    paper_rows = [r for r in report if r["fleet"] == "mountain_car"]
    res = Result(
        family, g, choice, report, choice_seed, seed, picks, summarize(held_rows, picks), summarize(paper_rows, picks),
        gates,
    )  # fmt: skip
    _write_summary(out / "robustness_summary.csv", res)
    return res


SUMMARY_COLUMNS = [
    "set",
    "design",
    "components",
    "worst",
    "worst_at",
    "median",
    "within",
    "points",
    "diverged_runs",
    "diverged_where_held",
]


def _write_summary(path: Path, res: Result) -> None:
    rows = [
        {**r, "set": name, "worst_at": point_name(r["worst_at"]) if r["worst_at"][0] else ""}
        for name, summary in (("held-out", res.held_out), ("paper", res.paper))
        for r in summary
    ]
    _write_csv(path, rows, SUMMARY_COLUMNS)


def _ratio_text(x: float) -> str:
    if math.isnan(x):
        return "n/a"
    return "diverged" if math.isinf(x) else f"{x:.3g}x"


def _summary_table(rows: Sequence[dict[str, Any]]) -> list[str]:
    lines = [
        "| design | components | worst ratio | decided at | median | within 10% | diverged runs "
        "| diverged where one held |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        at = point_name(r["worst_at"]) if r["worst_at"][0] else "n/a"
        lines.append(
            f"| {r['design']} | {r['components']} | {_ratio_text(r['worst'])} | {at} | {_ratio_text(r['median'])} | "
            f"{r['within']} of {r['points']} | {r['diverged_runs']} | {r['diverged_where_held']} |"
        )
    return lines


def section_lines(res: Result) -> list[str]:
    """The report's robustness section (also ``tailwncs robustness``'s ``robustness.md``)."""
    g = res.grid
    runs = res.report[0]["runs"] if res.report else "?"
    cruns = res.choice[0]["runs"] if res.choice else "?"
    robust = res.picks["robust choice"]
    cd = METHODS["CoDesign"]
    same = (cd.scheduler, cd.predictor, cd.policy) == robust
    lines = [
        "## Robustness: fleets no choice saw",
        "",
        f"Fleets drawn from one family: {res.family.describe()}. {len(g.train)} training fleets (draw seed "
        f"{TRAIN_DRAW_SEED}) and {len(g.held_out)} held-out fleets (draw seed {HELD_OUT_DRAW_SEED}); the paper's "
        f"setting (identical mountain cars, C = 1, i.i.d. fading) at M = {', '.join(map(str, g.paper_m))} joins "
        f"both. Every one of {len(g.designs)} candidate designs (every scheduler x predictor "
        f"{{{', '.join(sorted({d.split('+')[1] for d in g.designs}))}}} x policy {{tail, aware}}) runs at every "
        "point, the loss-aware rules on the drawn fleets; each also runs with the load-gated policy role `gated` "
        f"(`tail` at M <= {GATE_LOAD:g} C, `aware` beyond: its rows are those, not simulated again). Choices use seed "
        f"{res.choice_seed} ({cruns} runs per point, `robustness_choice.csv`); the tables are seed {res.seed} "
        f"({runs} runs per point, `robustness.csv`), which no choice saw.",
        "",
        f"- **robust choice** (`{design(*robust)}`): the design of least worst ratio to the per-point best "
        "over the training fleets and the paper's points. The shipped `CoDesign` preset is "
        f"`{design(cd.scheduler, cd.predictor, cd.policy)}`"
        + (", this choice." if same else "; this run chose another design."),
        *(
            [
                f"- **the gate's load**: over the same points, the gated design of least worst ratio at each load L "
                f"of {GATE_LOADS[0]}-{GATE_LOADS[-1]} (`robustness_gate.csv`); L = {g0['gate_load']:g} ranks first "
                f"(`{g0['design']}`, worst {_ratio_text(g0['worst'])}, median {_ratio_text(g0['median'])}). The "
                f"shipped `Scenario.gate_load` is {GATE_LOAD:g}"
                + (", this choice." if g0["gate_load"] == GATE_LOAD else "; this run chose another load.")
            ]
            if (g0 := (res.gates[0] if res.gates else None)) is not None
            else []
        ),
        *(
            [
                f"- **best hand rule** (`{design(*res.picks['best hand rule'])}`) and **learned** "
                f"(`{design(*res.picks['learned (its best)'])}`): the same choice among the hand-written schedulers, "
                "and among the learned scheduler's designs."
            ]
            if "learned (its best)" in res.picks and "best hand rule" in res.picks
            else []
        ),
        *[
            f"- **{label.removesuffix(' (its best)')}** (`{design(*key)}`): the same choice among the designs of the "
            f"scorer `{label.removesuffix(' (its best)')}.json`"
            + (
                f" (`tailwncs train-scheduler --family` on fleets of the family's training draw seed {TRAIN_DRAW_SEED})"
                if label.startswith(FAMILY_SCORER)
                else ""
            )
            + "."
            for label, key in res.picks.items()
            if label.endswith(" (its best)") and label != "learned (its best)"
        ],
        "- **per-fleet design**: at each point the cheapest design on the choice seed's runs of that point, what "
        "`tailwncs design` recommends for that fleet (its report runs are not seen).",
        "",
        "A ratio is a design's total cost over the lowest of every candidate at that point on the report's seed; "
        "'diverged' where it diverged in a run. 'Diverged where one held' counts the points where it diverged "
        "while some candidate held in every run.",
        "",
        f"**Held-out fleets** ({len(g.held_out)} points):",
        "",
        *_summary_table(res.held_out),
        "",
        f"**The paper's setting** ({len(g.paper_m)} points):",
        "",
        *_summary_table(res.paper),
        "",
        "![every reported design relative to the best, per point](fig_robustness.png)",
        "",
    ]
    return lines


def plot_robustness(res: Result, path: Path) -> Path:
    """Each reported design's ratio to the per-point best at every held-out and paper point (log
    scale from 1 to 3x; a design beyond, or diverged, sits on the top edge as an open triangle)."""
    import matplotlib.pyplot as plt
    import numpy as np

    rows = [r for r in res.report]
    table = ratios(rows)
    here = by_point(rows)
    points = sorted(here, key=_point_order)
    cap = 3.0  # near 1 is where the designs differ; a design beyond it sits on the top edge
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(points) + 2), 4.2))
    markers = "os^Dv<>ph*"
    for k, (label, pick) in enumerate(res.picks.items()):
        xs, ys, off = [], [], []
        for i, p in enumerate(points):
            key = pick.get(p) if isinstance(pick, dict) else pick
            if key is None or key not in table or p not in table[key] or math.isnan(table[key][p]):
                continue
            r = table[key][p]
            (off if r > cap else xs).append(i)
            if r <= cap:
                ys.append(r)
        offset = (k - len(res.picks) / 2) * 0.06
        style = {"color": f"C{k % 10}", "marker": markers[k % len(markers)], "ls": "none", "markersize": 5}
        ax.plot(np.array(xs) + offset, ys, label=label, **style)
        if off:
            ax.plot(np.array(off) + offset, [cap] * len(off), mfc="none", **{**style, "marker": "^"})
    ax.axhline(1.0, color="k", lw=0.8, ls=":")
    ax.axhline(WITHIN, color="k", lw=0.6, ls="--")
    ax.set_yscale("log")
    ax.set_ylim(0.98, cap * 1.08)
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    ax.yaxis.set_major_locator(FixedLocator([1.0, WITHIN, 1.25, 1.5, 2.0, 3.0]))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}x"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(range(len(points)))
    ax.set_xticklabels([point_name(p) for p in points], rotation=60, ha="right", fontsize=7)
    ax.set_ylabel(f"total cost / best at the point (seed {res.seed})")
    ax.set_title("Held-out fleets and the paper's setting: each design relative to the best", fontsize=10)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def robustness_command(
    out: Path,
    family: str | Path | None = None,
    quick: bool = False,
    runs: int | None = None,
    seed: int = 2,
    horizon: int = 1000,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    scorers: Sequence[str | Path] = (),
) -> Path:
    """``tailwncs robustness``: :func:`robustness` into ``out`` with ``robustness.md`` and
    ``fig_robustness.png``; returns the report's path."""
    from ..policy import shipped_policy_path
    from .leaderboard import choice_seed
    from .settings import check_experiment_args

    check_experiment_args(runs, horizon, seed, executor)
    import matplotlib

    matplotlib.use("Agg")
    fam = Family.from_toml(family) if family is not None else Family.shipped()
    out = Path(out)
    res = robustness(
        out, fam, quick, seed, choice_seed(seed), runs, None, horizon, executor, address, progress,
        scorers=[shipped_policy_path(FAMILY_SCORER), *scorers],
    )  # fmt: skip
    plot_robustness(res, out / "fig_robustness.png")
    path = out / "robustness.md"
    path.write_text("\n".join(section_lines(res)) + "\n")
    return path
