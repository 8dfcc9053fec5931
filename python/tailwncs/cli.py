"""The ``tailwncs`` command: simulate, train, reproduce, ablate, leaderboard, sweep, plot, fit-gpr,
and the listings of what it runs (methods, policies).

Every user error (a bad option, file or value, an output that cannot be written, a missing
optional extra) exits with status 2 and one ``error: ...`` line on stderr; Ctrl-C exits 130.
Outputs are checked for writability before any work starts.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from . import __version__
from ._args import EXTRAS, _check_int, _require, _writable_dir
from ._command import portable_command
from .errors import InvalidInputError, TailwncsError
from .names import NAMES, PREDICTORS, SCHEDULERS
from .train_command import add_train_parser

#: The ``--executor`` option's help (reproduce, ablate, sweep).
EXECUTOR_HELP = "where the chunks of runs run: this process (local, default) or Ray tasks (needs tailwncs[ray])"


def _writable_file(path: str, option: str) -> Path:
    """``path`` as a file that can be written (its directory created if needed)."""
    if not path:
        raise InvalidInputError(f"invalid `{option}`: expected a file path, got ''")
    p = Path(path)
    if p.is_dir():
        raise InvalidInputError(f"invalid `{option}`: expected a file path, got the directory {path!r}")
    _writable_dir(str(p.parent), option)
    if p.exists() and not os.access(p, os.W_OK):
        raise InvalidInputError(f"invalid `{option}`: cannot write {path!r} (permission denied)")
    return p


def _simulate(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from .scenario import Scenario
    from .sim import METRICS, simulate

    out = _writable_file(args.out, "--out") if args.out is not None else None
    if args.config and args.plant is not None:
        raise InvalidInputError("invalid `--plant`: expected it without --config (the scenario file names its plants)")
    if args.config:
        scenario = Scenario.from_toml(Path(args.config))
    else:
        scenario = Scenario.paper(num_systems=args.systems, plant=args.plant)
    if args.config and args.systems_given:
        scenario = Scenario.paper(num_systems=args.systems, system=scenario.systems[0]).replace(
            **{k: v for k, v in scenario.model_dump().items() if k != "systems"}
        )
    method = args.method
    if args.scheduler or args.predictor or args.policy:
        from .sim import resolve_method

        base = resolve_method(method)  # an unknown --method is an error, not silently Full
        method = {
            "scheduler": args.scheduler or base.scheduler,
            "predictor": args.predictor or base.predictor,
            "policy": args.policy or base.policy,
        }
    res = simulate(
        scenario,
        method,
        runs=args.runs,
        horizon=args.horizon,
        seed=args.seed,
        threads=args.threads,
        progress=not args.no_progress,
    )
    s = res.summary()
    # The header above the table, not as its title: a title wraps to the table's width, and the
    # fleet's text may hold brackets that rich would read as markup.
    print(res.header())
    table = Table()
    table.add_column("metric")
    table.add_column("mean", justify="right")
    table.add_column("95% CI", justify="right")
    for m in METRICS:
        table.add_row(m, f"{s[m]:.6g}", f"± {s[m + '_ci95']:.3g}")
    Console().print(table)
    if s["diverged_runs"]:
        slots = res.diverged_slot[res.diverged]
        Console().print(f"[yellow]{s['diverged_runs']} run(s) diverged (first at slot {int(slots.min())}); excluded.")
    if out is not None:
        res.to_parquet(out, command=shlex.join(["tailwncs", *args.argv]))
        Console().print(f"wrote {out}")
    return 0


def _train_scheduler(args: argparse.Namespace, command: str | None = None) -> int:
    cmd = command or portable_command(getattr(args, "argv", sys.argv[1:]))
    for option, value in (("--n-envs", args.n_envs), ("--horizon", args.horizon), ("--steps", args.steps)):
        _check_int(option, value, 1)
    _check_int("--seed", args.seed, 0)

    def ints(text: str) -> tuple[int, ...]:
        try:
            return tuple(int(v) for v in text.split(",") if v.strip())
        except ValueError:
            return ()

    ms, hidden = ints(args.num_systems), ints(args.hidden)
    if not ms or min(ms) < 1:
        raise InvalidInputError(
            f"invalid `--num-systems`: expected comma-separated system counts >= 1, got {args.num_systems!r}"
        )
    if not hidden or min(hidden) < 1:
        raise InvalidInputError(f"invalid `--hidden`: expected comma-separated layer widths >= 1, got {args.hidden!r}")
    family = None
    if args.family is not None:
        from .family import Family

        family = Family.from_toml(args.family)
        _check_int("--draw-seed", args.draw_seed, 0)
    _require(("gymnasium", "torch", "stable_baselines3"), "`train-scheduler`")
    out = _writable_dir(args.out, "--out")
    from .rl.train_scheduler import plot_learning_curve, train_scheduler

    r = train_scheduler(
        num_systems=ms,
        n_envs=args.n_envs,
        horizon=args.horizon,
        total_steps=args.steps,
        seed=args.seed,
        out=out,
        name=args.name,
        predictor=args.predictor,
        policy=args.policy,
        hidden=hidden,
        progress=not args.no_progress,
        command=cmd,
        family=family,
        class_features=args.class_features,
        draw_seed=args.draw_seed,
        fleet_per=args.fleet_per,
    )
    fig = plot_learning_curve(r.log_path, out / f"{args.name}_curve.png")
    print(f"wrote {r.weights_path}, {r.log_path} and {fig}; final mean return {r.returns[-1]:.4g}")
    return 0


def _experiment_args(args: argparse.Namespace) -> dict:
    """The options reproduce and ablate share, checked (the output directory is created and
    checked for writability, a missing extra reported) before any work starts."""
    if args.runs is not None and args.runs < 2:
        raise InvalidInputError(
            f"invalid `--runs`: expected an integer >= 2 (for confidence intervals), got {args.runs}"
        )
    _check_int("--horizon", args.horizon, 1)
    _check_int("--seed", args.seed, 0)
    if args.executor == "ray":
        _require(("ray",), "`--executor ray`")
    out = _writable_dir(args.out, "--out")
    keys = ("quick", "runs", "seed", "horizon", "executor", "address")
    return {"out": out, **{k: getattr(args, k) for k in keys}}


def _reproduce(args: argparse.Namespace) -> int:
    if args.retrain:
        _require(("gymnasium", "torch", "stable_baselines3"), "`reproduce --retrain`")
    kwargs = _experiment_args(args)
    from .experiments.reproduce import reproduce

    reproduce(retrain=args.retrain, **kwargs)
    return 0


def _ablate(args: argparse.Namespace) -> int:
    from .experiments.ablate import ablate

    ablate(**_experiment_args(args))
    print(f"wrote {Path(args.out) / 'ablation.csv'}, {Path(args.out) / 'fig_ablation.png'} and report.md")
    return 0


def _leaderboard(args: argparse.Namespace) -> int:
    from .experiments.leaderboard import board_command

    report = board_command(**_experiment_args(args))
    out = Path(args.out)
    print(f"wrote {out / 'leaderboard.csv'}, {out / 'learned_by_m.csv'}, their stores, the figures and {report}")
    return 0


def _int_list(text: str) -> list[int]:
    """``6,12,21`` as integers (argparse reports a bad value with the option's name)."""
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}") from None


def _runs_and_executor(args: argparse.Namespace) -> None:
    """The checks design and robustness share: ``--runs`` None or >= 2, Ray installed for ``--executor ray``."""
    if args.runs is not None and args.runs < 2:
        raise InvalidInputError(
            f"invalid `--runs`: expected an integer >= 2 (for confidence intervals), got {args.runs}"
        )
    if args.executor == "ray":
        _require(("ray",), "`--executor ray`")


def _design(args: argparse.Namespace) -> int:
    _runs_and_executor(args)
    if args.train:
        _require(("gymnasium", "torch", "stable_baselines3"), "`design --train`")
    if args.train_epochs is not None and args.train_epochs < 1:
        raise InvalidInputError(f"invalid `--train-epochs`: expected an integer >= 1, got {args.train_epochs}")
    out = _writable_dir(args.out, "--out")
    from .experiments.design import design_command

    report = design_command(
        args.fleet, out, args.systems, args.channels, args.quick, args.runs, args.seed, args.horizon,
        args.executor, args.address, train=args.train, train_epochs=args.train_epochs,
    )  # fmt: skip
    print(f"wrote {out / 'design.csv'}, {out / 'recommended.json'}, {out / 'fig_design.png'} and {report}")
    return 0


def _robustness(args: argparse.Namespace) -> int:
    _runs_and_executor(args)
    out = _writable_dir(args.out, "--out")
    from .experiments.robustness import robustness_command

    for s in args.scorer or ():
        if not Path(s).is_file():
            raise InvalidInputError(f"invalid `--scorer`: expected a scorer .json file, got {s!r}")
    report = robustness_command(
        out, args.family, args.quick, args.runs, args.seed, args.horizon, args.executor, args.address,
        scorers=args.scorer or (),
    )  # fmt: skip
    print(
        f"wrote {out / 'robustness.csv'}, {out / 'robustness_summary.csv'}, {out / 'fig_robustness.png'} and {report}"
    )
    return 0


def _plot(args: argparse.Namespace) -> int:
    from .experiments.plot import plot_store

    if args.out is not None:
        _writable_dir(str(Path(args.out).resolve().parent), "--out")
    path = plot_store(args.store, args.x, args.y, hue=args.hue, log=args.log, out=args.out)
    print(f"wrote {path}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from .experiments.sweep import SweepSpec, summarize, sweep

    spec = SweepSpec.from_toml(args.file)
    if args.executor == "ray":
        _require(("ray",), "`--executor ray`")
    out = _writable_dir(args.out, "--out")
    table = sweep(spec, out, executor=args.executor, address=args.address)
    rows = summarize(table)
    t = Table(title=f"sweep {args.file}: {table.num_rows} rows in {args.out}")
    axes = spec.axis_names
    for col in ("method", *axes, "runs", "total_cost", "stability_cost", "comm_cost", "fairness", "ca_differs"):
        t.add_column(col)
    for r in rows:
        t.add_row(
            r["method"],
            *(str(r[a]) for a in axes),
            str(r["runs"]),
            *(f"{r[k]:.4g} ± {r[k + '_ci95']:.2g}" for k in ("total_cost", "stability_cost", "comm_cost")),
            f"{r['fairness']:.3g}",
            f"{r['ca_differs']:.3g}",
        )
    Console().print(t)
    return 0


def _fit_gpr(args: argparse.Namespace) -> int:
    _check_int("--seed", args.seed, 0)
    out = _writable_file(args.out, "--out") if args.out is not None else None
    from .experiments.gpr_fit import fit_gpr_defaults

    fit_gpr_defaults(out=out, seed=args.seed)
    return 0


def _methods(args: argparse.Namespace) -> int:
    from .catalog import METHOD_COLUMNS, method_rows

    # Plain aligned columns, not a rich table: a table narrower than its text truncates the names.
    rows = [dict(METHOD_COLUMNS), *method_rows()]
    widths = {key: max(len(row[key]) for row in rows) for key in METHOD_COLUMNS}
    for row in rows:
        print("  ".join(f"{row[key]:<{widths[key]}}" for key in METHOD_COLUMNS).rstrip())
    print(
        "\ntail, classic and aware name a scenario's tail_policy, classic_policy and aware_policy, by default the\n"
        "shipped policy of that role trained on each system's plant: the last three columns are the policies\n"
        "they run in Scenario.paper (the mountain car), Scenario.paper(plant='linear') and Scenario.authors.\n"
        "gated is tail on a fleet of load M / C <= the scenario's gate_load (5), aware on a heavier one.\n"
        "The learned scheduler is the shipped scorer `scheduler` (`tailwncs policies`)."
    )
    return 0


def _policies(args: argparse.Namespace) -> int:
    from .catalog import POLICY_COLUMNS, policy_rows

    # One block per policy rather than a table: the plant and command texts are long, and a
    # block keeps each of them whole on one line (greppable, copyable).
    width = max(len(c) for c in POLICY_COLUMNS[1:])
    for row in policy_rows():
        print(row["name"])
        for col in POLICY_COLUMNS[1:]:
            print(f"  {col:<{width}}  {row[col]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .experiments.executors import EXECUTORS
    from .policy import NAMED_POLICIES
    from .sim import METHODS

    p = argparse.ArgumentParser(prog="tailwncs", description=__doc__)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate a method on a scenario and print the summary")
    s.add_argument(
        "--method",
        default="Full",
        help=f"a preset: {', '.join(METHODS)} (default Full; `tailwncs methods` lists their components)",
    )
    s.add_argument("--scheduler", choices=SCHEDULERS, help="replace the method's scheduler")
    s.add_argument("--predictor", choices=PREDICTORS, help="replace the method's predictor")
    s.add_argument(
        "--policy",
        help=f"replace the method's policy: {', '.join(NAMED_POLICIES)} or a policy .json file "
        "(`tailwncs policies` lists the shipped ones)",
    )
    s.add_argument("--systems", type=int, default=6, help="number of systems M (default 6; resizes --config's fleet)")
    s.add_argument("--runs", type=int, default=100, help="independent runs (default 100)")
    s.add_argument("--horizon", type=int, default=1000, help="slots per run K (default 1000, the paper's)")
    s.add_argument("--seed", type=int, default=0, help="seed of the runs' random streams (default 0)")
    s.add_argument("--threads", type=int, default=0, help="worker threads of the core (default 0: every core)")
    s.add_argument(
        "--plant",
        choices=NAMES["plant"],
        help="without --config: the plant of Scenario.paper (default mountain_car, the paper as written; "
        "linear: the linearization of eq. 31), each system controlled by the policies trained on it",
    )
    s.add_argument("--config", help="scenario TOML file (default: Scenario.paper with --systems and --plant)")
    s.add_argument("--out", help="write per-run, per-system results to this Parquet file")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_simulate)

    add_train_parser(sub)

    ts = sub.add_parser(
        "train-scheduler",
        help="train a learned uplink scheduler with PPO in the Rust-stepped SchedulingVecEnv (needs tailwncs[rl])",
    )
    ts.add_argument(
        "--num-systems",
        default="3,6,9,12,15,18,21",
        help="comma-separated M of the environments, dealt to them in turn (default 3,6,...,21)",
    )
    ts.add_argument(
        "--family",
        default=None,
        help="family TOML file ([family] ranges): environment i runs fleet i of its draw (replaces --num-systems)",
    )
    ts.add_argument(
        "--draw-seed",
        type=int,
        default=1,
        help="with --family: the draw seed of the fleets (default 1, the training draw)",
    )
    ts.add_argument(
        "--fleet-per",
        choices=("episode", "environment"),
        default="episode",
        help="with --family: draw a fleet for every episode (default) or one per environment for the run",
    )
    ts.add_argument("--n-envs", type=int, default=28, help="environments stepped together (default 28)")
    ts.add_argument("--horizon", type=int, default=200, help="slots per episode (default 200)")
    ts.add_argument("--steps", type=int, default=1_000_000, help="environment steps in all (default 1e6)")
    ts.add_argument(
        "--predictor", choices=PREDICTORS, default="kalman", help="every system's predictor (default kalman)"
    )
    ts.add_argument("--policy", default="aware", help="every controller's policy (default aware, the V1+A one)")
    ts.add_argument("--hidden", default="32,32", help="hidden widths of the scorer (default 32,32)")
    ts.add_argument(
        "--class-features",
        action="store_true",
        help="the scorer also takes each system's class descriptors (its plant's growth, noise and path loss)",
    )
    ts.add_argument("--name", default="scheduler", help="file name of the scorer (default scheduler)")
    ts.add_argument("--seed", type=int, default=0, help="seed of the environments and of PPO (default 0)")
    ts.add_argument("--out", default="policies", help="output directory (default policies)")
    ts.add_argument("--no-progress", action="store_true", help="no progress bar")
    ts.set_defaults(func=_train_scheduler)

    r = sub.add_parser("reproduce", help="the paper's experiments: figures, summary.csv, report.md")
    r.add_argument("--quick", action="store_true", help="fewer runs, about a minute")
    r.add_argument("--out", default="reproduce-out", help="output directory (default reproduce-out; resumed)")
    r.add_argument("--retrain", action="store_true", help="retrain the RL policies (needs tailwncs[rl])")
    r.add_argument("--runs", type=int, default=None, help="override the number of runs")
    r.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    r.add_argument("--horizon", type=int, default=1000, help="slots per run (default 1000, the paper's)")
    r.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    r.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    r.set_defaults(func=_reproduce)

    a = sub.add_parser(
        "ablate", help="one-factor ablation between the paper as written and the authors' scripts (Full vs V1)"
    )
    a.add_argument("--quick", action="store_true", help="4 runs per cell, about two minutes")
    a.add_argument("--out", default="ablate-out", help="output directory (default ablate-out; resumed)")
    a.add_argument("--runs", type=int, default=None, help="runs per cell (default 20; 4 with --quick)")
    a.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    a.add_argument("--horizon", type=int, default=1000, help="slots per run (default 1000, the paper's)")
    a.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    a.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    a.set_defaults(func=_ablate)

    lb = sub.add_parser(
        "leaderboard",
        help="every scheduler x predictor x policy on two fleets, and the learned scheduler at every M, on the store",
    )
    lb.add_argument("--quick", action="store_true", help="4 runs per point and 4 values of M")
    lb.add_argument("--out", default="leaderboard-out", help="stores, CSV, figures and report.md (resumed)")
    lb.add_argument("--runs", type=int, default=None, help="runs per point (default 20; 4 with --quick)")
    lb.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    lb.add_argument("--horizon", type=int, default=1000, help="slots per run (default 1000, the paper's)")
    lb.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    lb.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    lb.set_defaults(func=_leaderboard)

    de = sub.add_parser(
        "design",
        help="the design for your fleet: every scheduler x predictor x policy on it, chosen on seed 1 and "
        "reported on another, on the store",
    )
    de.add_argument("fleet", help="fleet TOML file: its [[systems]] (the loop classes) and scenario fields")
    de.add_argument(
        "--systems", type=_int_list, default=None, help="numbers of systems M, e.g. 6,12,21 (default: the file's)"
    )
    de.add_argument(
        "--channels", type=_int_list, default=None, help="sub-channels C, e.g. 1,2 (default: the file's channels)"
    )
    de.add_argument("--quick", action="store_true", help="4 runs per point, the predictors kalman and ekf only")
    de.add_argument("--out", default="design-out", help="stores, CSVs, design.md, recommended.json (resumed)")
    de.add_argument("--runs", type=int, default=None, help="runs per point (default 20; 4 with --quick)")
    de.add_argument("--seed", type=int, default=2, help="the report's seed (default 2; the choice is on seed 1)")
    de.add_argument("--horizon", type=int, default=None, help="slots per run (default 1000)")
    de.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    de.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    de.add_argument(
        "--train",
        action="store_true",
        help="also train each class's own age-aware policy (tail_age's recipe; needs tailwncs[rl]) and run every "
        "scheduler x predictor with it, as the policy 'class'",
    )
    de.add_argument(
        "--train-epochs", type=int, default=None, help="with --train: epochs per class (default 200; 40 with --quick)"
    )
    de.set_defaults(func=_design)

    rb = sub.add_parser(
        "robustness",
        help="which design holds on fleets no choice saw: candidates on fleets drawn from a family, "
        "chosen on training fleets, reported on held-out ones",
    )
    rb.add_argument(
        "--family", default=None, help="family TOML file ([family] ranges; default the shipped family.toml)"
    )
    rb.add_argument("--quick", action="store_true", help="2 + 2 fleets, 4 runs, the predictors kalman and ekf")
    rb.add_argument("--out", default="robustness-out", help="stores, fleets, CSVs, robustness.md (resumed)")
    rb.add_argument("--runs", type=int, default=None, help="report runs per point (default 20; 4 with --quick)")
    rb.add_argument("--seed", type=int, default=2, help="the report's seed (default 2; the choice is on seed 1)")
    rb.add_argument("--horizon", type=int, default=1000, help="slots per run (default 1000, the paper's)")
    rb.add_argument(
        "--scorer",
        action="append",
        default=None,
        help="a scorer file of train-scheduler, a further learned scheduler named by its stem (repeatable)",
    )
    rb.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    rb.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    rb.set_defaults(func=_robustness)

    w = sub.add_parser("sweep", help="a parameter sweep (TOML file) into a resumable Parquet store, local or on Ray")
    w.add_argument("file", help="sweep TOML file")
    w.add_argument("--out", required=True, help="Parquet store directory (resumed if it exists)")
    w.add_argument("--executor", choices=EXECUTORS, default="local", help=EXECUTOR_HELP)
    w.add_argument("--address", default=None, help="Ray cluster address (default: start Ray locally)")
    w.set_defaults(func=_sweep)

    pl = sub.add_parser("plot", help="mean and 95%% CI of a metric against an axis, from a sweep store")
    pl.add_argument("store", help="sweep store directory (written by sweep, reproduce or ablate)")
    pl.add_argument("--x", required=True, help="axis of the sweep (or method) on the horizontal axis")
    pl.add_argument("--y", required=True, help="metric (total_cost, stability_cost, aoi, ...)")
    pl.add_argument("--hue", default="method", help="one line per value of this column (default: method)")
    pl.add_argument("--log", action="store_true", help="logarithmic y axis")
    pl.add_argument("--out", default=None, help="PNG file (default: STORE-Y-vs-X.png beside the store)")
    pl.set_defaults(func=_plot)

    g = sub.add_parser("fit-gpr", help="choose GPR hyperparameters by maximizing the LML on pilot trajectories")
    g.add_argument("--out", default=None, help="write the TOML record here")
    g.add_argument("--seed", type=int, default=0, help="seed of the pilot trajectories (default 0)")
    g.set_defaults(func=_fit_gpr)

    me = sub.add_parser("methods", help="list every method preset with its scheduler, predictor and policy")
    me.set_defaults(func=_methods)
    po = sub.add_parser(
        "policies",
        help="list every shipped policy and scheduler with its metadata: plant, observation, predictor, "
        "age process or family, and command",
    )
    po.set_defaults(func=_policies)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    args.systems_given = "--systems" in argv
    args.epochs_given = "--epochs" in argv
    args.argv = list(argv)
    try:
        return int(args.func(args))
    except TailwncsError as exc:
        return _error(str(exc))
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        return _error(f"{exc.strerror or exc}{where}")
    except ModuleNotFoundError as exc:
        root = (exc.name or "").split(".")[0]
        if root not in EXTRAS:
            raise
        extra = EXTRAS[root]
        return _error(
            f"`{args.command}` needs the `{extra}` extra ({root} is not installed); install it with: "
            f"pip install 'tailwncs[{extra}]'"
        )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def _error(message: str) -> int:
    """Prints ``error: message`` as one line on stderr; the exit status of a user error."""
    print("error: " + " ".join(message.split()), file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
