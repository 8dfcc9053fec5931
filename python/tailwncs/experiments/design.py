"""``tailwncs design FLEET.toml``: the design for a user's fleet (issue 30, item 3).

Every candidate design (every scheduler, the learned one included, x predictor x the shipped
policies' roles {tail, aware}, with LQR in place of a role that has no policy for the fleet's
plants: :func:`candidate_policies`) runs on the user's fleet, its loop classes cycled to each M asked
(default: the file's own systems) at each C asked (default: the file's ``channels``), with the
file's scenario fields (channel, power, path losses, fading, ...). Both grids are sweeps
(:mod:`.sweep`) on resumable Parquet stores, on the local or the Ray executor, with progress bars.

The choice and the report use different seeds: each point's design, and one design for every
point (the least worst ratio to the per-point best), are chosen on the choice seed's runs
(``store-choice``, ``design_choice.csv``) and reported on the report seed's (``store``,
``design.csv``), which no choice saw. ``design.md`` has the ranked table per point with 95%
confidence intervals, ``recommended.json`` the recommended design as a method that ``simulate``,
``sweep`` and ``ablate`` accept (``--method recommended.json``), and ``fig_design.png`` every
scheduler's best design relative to the best per point.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError
from ..policy import GATE_LOAD, GATED, concrete_role
from ..scenario import Scenario
from .leaderboard import LEADERBOARD_POLICIES, LEADERBOARD_PREDICTORS, _fmt, _key, _run, design, plot_leaderboard
from .settings import check_experiment_args

#: What ``--quick`` runs: 4 runs per point (of the full 1000 slots) and the two model predictors
#: (the linearized rollout and the plant's own map, which cost alike; holding the last reception and
#: the residual GP are left out).
QUICK = {"runs": 4, "horizon": 1000, "predictors": ("kalman", "ekf")}
#: The seed every choice is made on; the report's seed must be another.
CHOICE_SEED = 1
#: ``--train``: the recipe of the shipped ``tail_age`` (its meta's command) per class of the fleet,
#: with the plant's own map as the predictor: the information under round robin over M drawn per
#: episode from 1 to the largest of 21 and the M asked, the state+age+cov input, 50-slot episodes,
#: 160 episodes per epoch, seed 0; ``--quick`` trains 40 epochs instead of 200. The predictor was
#: chosen on seed 1 between kalman (tail_age's) and ekf on fleet3's classes at M = 6 and 21 (ekf:
#: 0.98x tail_age's total cost at M = 6, 1.005x at M = 21 under CoDesign; kalman 1.03x and 1.00x).
TRAIN_RECIPE = {
    "predictor": "ekf",
    "observation": "state+age+cov",
    "horizon": 50,
    "episodes_per_epoch": 160,
    "epochs": 200,
    "seed": 0,
}
QUICK_TRAIN_EPOCHS = 40
#: ``--train`` on a fleet whose plants are all of one of these: the recipe's episode length and
#: discount replaced by the plant's, chosen on seed 1 from 100-epoch runs (docs/own_plant.md: the
#: cart-pole's cart drifts over a hundred 20 ms slots, which 50-slot episodes at 0.9 never see, and
#: their policies let the poles fall).
PLANT_TRAIN_RECIPE: dict[str, dict[str, Any]] = {"cart_pole": {"horizon": 200, "gamma": 0.99}}
#: The policy label of the designs that run each class's own trained age-aware policy.
CLASS_POLICY = "class"
#: The candidate policy of a fleet on which a role of ``LEADERBOARD_POLICIES`` has no policy: each
#: system's LQR gain on its model (A, B), which every plant has.
FALLBACK_POLICY = "lqr"


def candidate_policies(scenario: Scenario) -> tuple[str, ...]:
    """The policies ``design`` runs on ``scenario``: every role of ``LEADERBOARD_POLICIES`` that each
    of its systems can run (its own ``policies`` entry, the scenario's ``*_policy`` field, or the
    shipped policy trained on its plant), then ``FALLBACK_POLICY`` if some role has none (a fleet of
    plants no shipped policy was trained on, such as cart-poles, runs LQR in its place)."""
    from ..sim import has_role_policy

    roles = [role for role in LEADERBOARD_POLICIES if has_role_policy(scenario, role)]
    if len(roles) < len(LEADERBOARD_POLICIES):
        roles.append(FALLBACK_POLICY)
    return tuple(roles)


def design_spec(
    fleet: str | Path,
    scenario: Scenario,
    ms: Sequence[int],
    cs: Sequence[int],
    runs: int,
    horizon: int,
    seed: int,
    predictors: Sequence[str] = LEADERBOARD_PREDICTORS,
    policies: Sequence[str] = LEADERBOARD_POLICIES,
) -> dict[str, Any]:
    """The candidates as a sweep: cells (M, C) of the fleet file's classes, every scheduler x
    ``predictors`` x ``policies`` as a method, one chunk of ``runs`` per point."""
    from ..sim import SCHEDULERS

    fields = scenario.model_dump(mode="json")
    fields.pop("systems")
    fields.pop("channels")
    return {
        "base": "paper",
        "methods": [design(s, p, q) for s in SCHEDULERS for p in predictors for q in policies],
        "runs": runs,
        "horizon": horizon,
        "seed": seed,
        "chunk_runs": runs,
        "scenario": fields,
        "axes": {"fleet": [str(fleet)], "num_systems": list(ms), "channels": list(cs)},
    }


def _points(rows: list[dict[str, Any]]) -> list[tuple[int, int]]:
    return sorted({(r["num_systems"], r["channels"]) for r in rows})


def _at(rows: list[dict[str, Any]], point: tuple[int, int]) -> dict[tuple[str, str, str], dict[str, Any]]:
    return {_key(r): r for r in rows if (r["num_systems"], r["channels"]) == point}


def robust_choice(rows: list[dict[str, Any]]) -> tuple[tuple[str, str, str], float]:
    """The design of least worst ratio to the per-point best over every point of ``rows`` (a
    design diverged at a point has ratio +inf there), and that ratio: the robustness
    grid's choice (:func:`.robustness.least_worst`) on one fleet's points."""
    from .robustness import least_worst

    return least_worst(rows)


def design_lines(
    fleet: str | Path,
    choice: list[dict[str, Any]],
    report: list[dict[str, Any]],
    cseed: int,
    top: int = 10,
    gate_load: float = GATE_LOAD,
) -> list[str]:
    """``design.md``: the recommendation, then per point the ranked designs on the report's seed
    (each simulated design once; the rows of the ``gated`` role at ``gate_load`` join the choice)."""
    rec, worst = robust_choice(choice)
    seed = report[0]["seed"] if report else "?"
    runs = report[0]["runs"] if report else "?"
    lines = [
        f"# The design for `{Path(fleet).name}`",
        "",
        f"Every scheduler x predictor x policy, {runs} runs per point. The designs are chosen on seed {cseed} "
        f"(`design_choice.csv`) and reported on seed {seed} (`design.csv`), which no choice saw.",
        "",
        f"**Recommended: `{design(*rec)}`** (`recommended.json`): of every design, the least worst ratio to "
        f"the per-point best on seed {cseed}, {_fmt(worst)}x. On seed {seed}:",
        "",
        "| M | C | recommended | its rank | its ratio to the best | best here | chosen here on seed "
        f"{cseed} | its cost here |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for point in _points(report):
        here = _at(report, point)
        ranked = sorted(
            (r for r in here.values() if r["policy"] != GATED),
            key=lambda r: (not math.isfinite(r["total_cost"]), r["total_cost"]),
        )
        best = ranked[0]
        # A gated recommendation's row at the point is the row of the role it plays there.
        got = here.get((rec[0], rec[1], concrete_role(rec[2], point[0], point[1], gate_load)))
        rank = ranked.index(got) + 1 if got else "n/a"
        ratio = got["total_cost"] / best["total_cost"] if got and best["total_cost"] > 0 else math.nan
        ch = [r for r in _at(choice, point).values() if math.isfinite(r["total_cost"])]
        local = min(ch, key=lambda r: r["total_cost"]) if ch else None
        local_here = here.get(_key(local)) if local else None
        lines.append(
            f"| {point[0]} | {point[1]} | {_fmt(got['total_cost']) if got else 'n/a'} | {rank} | {_fmt(ratio)} | "
            f"{design(*_key(best))} {_fmt(best['total_cost'])} | {design(*_key(local)) if local else 'n/a'} | "
            f"{_fmt(local_here['total_cost']) if local_here else 'n/a'} |"
        )
    for point in _points(report):
        # The ranking lists each simulated design once; a gated recommendation marks its role's row.
        ranked = sorted(
            (r for r in _at(report, point).values() if r["policy"] != GATED),
            key=lambda r: (not math.isfinite(r["total_cost"]), r["total_cost"]),
        )
        shown = (rec[0], rec[1], concrete_role(rec[2], point[0], point[1], gate_load))
        lines += ["", f"**M = {point[0]}, C = {point[1]}** (seed {seed})", ""]
        lines += ["| rank | design | total cost | 95% CI | diverged |", "|---|---|---|---|---|"]
        for i, r in enumerate(ranked):
            if i < top or _key(r) == shown:
                mark = ""
                if _key(r) == shown:
                    mark = f" (recommended: {design(*rec)})" if rec != shown else " (recommended)"
                lines.append(
                    f"| {i + 1} | {design(*_key(r))}{mark} | {_fmt(r['total_cost'])} | "
                    f"{_fmt(r['total_cost_ci95'])} | {r['diverged_runs']} |"
                )
    lines += ["", "![every scheduler relative to the best](fig_design.png)", ""]
    return lines


def train_classes(fleet: str | Path, out: Path, ms: Sequence[int], epochs: int) -> Path:
    """One age-aware policy per class of ``fleet`` (``tailwncs train --config`` with
    :data:`TRAIN_RECIPE`) into ``out``; returns the fleet file naming them (``class_fleet.toml``).
    A fleet file already there is reused: an interrupted design resumes without training again."""
    import shlex

    from ..train_command import parse_train_command, train

    fleet_file = out / f"{CLASS_POLICY}_fleet.toml"
    if fleet_file.exists():
        return fleet_file
    argv = train_argv(fleet, out, ms, epochs)
    args = parse_train_command(shlex.join(["tailwncs", "train", *argv]))
    args.argv = ["train", *argv]  # the command each policy records
    train(args)
    return fleet_file


def train_argv(fleet: str | Path, out: Path, ms: Sequence[int], epochs: int) -> list[str]:
    """The ``tailwncs train`` arguments of :func:`train_classes`: :data:`TRAIN_RECIPE`, with
    :data:`PLANT_TRAIN_RECIPE`'s entry where every plant of the fleet is that plant."""
    plants = {s.plant for s in Scenario.from_toml(Path(fleet)).systems}
    own = PLANT_TRAIN_RECIPE.get(plants.pop(), {}) if len(plants) == 1 else {}
    r = {**TRAIN_RECIPE, **own}
    argv = [
        "--config", str(fleet), "--predictor", str(r["predictor"]), "--observation", str(r["observation"]),
        "--num-systems", f"1-{max(21, *ms)}", "--horizon", str(r["horizon"]), "--epochs", str(epochs),
        "--episodes-per-epoch", str(r["episodes_per_epoch"]), "--seed", str(r["seed"]), "--out", str(out),
        "--name", CLASS_POLICY,
    ]  # fmt: skip
    if "gamma" in r:
        argv += ["--gamma", str(r["gamma"])]
    return argv


def _as_class(rows: list[dict[str, Any]], fleet: str | Path) -> list[dict[str, Any]]:
    # The class-trained fleet's rows are designs of the user's fleet with policy "class".
    return [{**r, "policy": CLASS_POLICY, "fleet": str(fleet)} for r in rows]


def design_command(
    fleet: str | Path,
    out: Path,
    systems: Sequence[int] | None = None,
    channels: Sequence[int] | None = None,
    quick: bool = False,
    runs: int | None = None,
    seed: int = 2,
    horizon: int | None = None,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    train: bool = False,
    train_epochs: int | None = None,
) -> Path:
    """``tailwncs design``: the candidates on the fleet file ``fleet`` at M in ``systems`` (default
    its own number of systems) and C in ``channels`` (default its ``channels``), on the choice seed
    and on ``seed``, into ``out`` (resumed); returns ``out/design.md``. With ``train``, each class's
    own age-aware policy is trained first (:func:`train_classes`, into ``out/policies``) and every
    scheduler x predictor runs with it too, as the policy ``class``."""
    scenario = Scenario.from_toml(Path(fleet))
    if seed == CHOICE_SEED:
        raise InvalidInputError(
            f"invalid `seed`: expected a report seed other than the choice seed {CHOICE_SEED}, got {seed}"
        )
    runs = runs or (QUICK["runs"] if quick else 20)
    horizon = horizon or (QUICK["horizon"] if quick else 1000)
    check_experiment_args(runs, horizon, seed, executor)
    ms = list(systems) if systems else [scenario.num_systems]
    cs = list(channels) if channels else [scenario.channels]
    for name, vals in (("systems", ms), ("channels", cs)):
        if any(not isinstance(v, int) or isinstance(v, bool) or v < 1 for v in vals):
            raise InvalidInputError(f"invalid `{name}`: expected integers >= 1, got {vals}")
    predictors = QUICK["predictors"] if quick else LEADERBOARD_PREDICTORS
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    policies = candidate_policies(scenario)
    grid = {"ms": ms, "cs": cs, "runs": runs, "horizon": horizon, "predictors": predictors, "policies": policies}
    from .executors import session

    trained = None
    if train:
        epochs = train_epochs or (QUICK_TRAIN_EPOCHS if quick else int(TRAIN_RECIPE["epochs"]))
        trained = train_classes(fleet, out / "policies", ms, epochs)
    with session(executor, address):
        choice = _run(
            design_spec(fleet, scenario, seed=CHOICE_SEED, **grid),  # type: ignore[arg-type]
            out / "store-choice", out / "design_choice.csv", executor, address, progress,
        )  # fmt: skip
        report = _run(
            design_spec(fleet, scenario, seed=seed, **grid),  # type: ignore[arg-type]
            out / "store", out / "design.csv", executor, address, progress,
        )  # fmt: skip
        if trained is not None:
            own = {**grid, "policies": ("aware",)}
            choice += _as_class(_run(
                design_spec(trained, scenario, seed=CHOICE_SEED, **own),  # type: ignore[arg-type]
                out / "store-choice-class", out / "design_choice_class.csv", executor, address, progress,
            ), fleet)  # fmt: skip
            report += _as_class(_run(
                design_spec(trained, scenario, seed=seed, **own),  # type: ignore[arg-type]
                out / "store-class", out / "design_class.csv", executor, address, progress,
            ), fleet)  # fmt: skip
    if {"tail", "aware"} <= set(policies):
        from .robustness import gated_rows

        # The load-gated role's rows are its tail or aware rows: it joins the choice unsimulated.
        choice += gated_rows(choice, scenario.gate_load)
        report += gated_rows(report, scenario.gate_load)
    rec, _ = robust_choice(choice)
    # A class-trained design is the age-aware role on the fleet file that names each class's policy.
    method = {"scheduler": rec[0], "predictor": rec[1], "policy": "aware" if rec[2] == CLASS_POLICY else rec[2]}
    method["name"] = design(*rec)
    tmp = out / "recommended.json.tmp"
    tmp.write_text(json.dumps(method, indent=2) + "\n")
    tmp.replace(out / "recommended.json")
    if rec[2] == CLASS_POLICY and trained is not None:
        import shutil

        shutil.copyfile(trained, out / "recommended_fleet.toml")
    import matplotlib

    matplotlib.use("Agg")
    plot_leaderboard([r for r in report if r["policy"] != GATED], out / "fig_design.png")
    path = out / "design.md"
    lines = design_lines(fleet, choice, report, CHOICE_SEED, gate_load=scenario.gate_load)
    if trained is not None:
        lines[3:3] = [
            "",
            f"Policy `{CLASS_POLICY}`: each class's own age-aware policy, trained for this fleet "
            f"(`policies/`, the shipped `tail_age`'s recipe with the ekf predictor, a cart-pole fleet's with "
            f"200-slot episodes at discount 0.99; `{trained.name}` names them per system)."
            + (
                " The recommended design runs them: `tailwncs simulate --config recommended_fleet.toml --method "
                "recommended.json`."
                if rec[2] == CLASS_POLICY
                else ""
            ),
        ]
    path.write_text("\n".join(lines) + "\n")
    return path
