"""The ``tailwncs train`` command: its arguments and what it runs. Below the command line, so that
``reproduce --retrain`` reruns the shipped policies' recorded commands without importing the CLI.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ._args import _check_int, _num_systems, _require, _writable_dir
from ._command import portable_command
from .errors import InvalidInputError
from .names import NAMES, OBSERVATION_NAMES, TRAINING_PREDICTORS


def add_train_parser(sub: Any) -> argparse.ArgumentParser:
    """The ``train`` sub-command on the sub-parsers ``sub``."""
    t = sub.add_parser(
        "train",
        help="train a tail or classic policy: PPO/SAC with stable-baselines3 (needs tailwncs[rl]), or eNAC "
        "(numpy) for the authors' linear-Gaussian policy",
    )
    t.add_argument(
        "--objective",
        choices=["tail", "classic"],
        default="tail",
        help="the stage cost: tail (x^T Q x only outside the tail bound eta) or classic (LQR; default tail)",
    )
    t.add_argument(
        "--algo",
        choices=["ppo", "sac", "enac"],
        default="ppo",
        help="enac: the authors' setting (linear-Gaussian policy, their RL mountain car; --policy is ignored)",
    )
    t.add_argument("--policy", choices=["linear", "mlp"], default="mlp", help="the actor: linear or mlp (default mlp)")
    t.add_argument("--epochs", type=int, default=100, help="training epochs (default 100; 30 with --algo enac)")
    t.add_argument("--episodes-per-epoch", type=int, default=200, help="episodes per epoch (default 200)")
    t.add_argument("--n-envs", type=int, default=8, help="environments stepped together (default 8)")
    t.add_argument("--hidden", default="16,16", help="hidden layer widths of an MLP actor (default 16,16)")
    t.add_argument(
        "--aoi-period",
        type=int,
        default=1,
        help="train under stale information: the state is received every N steps (round robin over N systems)",
    )
    t.add_argument(
        "--stale-observation",
        choices=["last", "model"],
        default="model",
        help="between receptions observe the last reception or its model rollout with the applied actions",
    )
    t.add_argument(
        "--plant",
        choices=NAMES["plant"],
        default=None,
        help="the plant trained on (default: linear, the linearized mountain car, or --config's)",
    )
    t.add_argument(
        "--config",
        help="a scenario TOML: one policy per class of its fleet (identical systems), trained on the "
        "information round robin over the fleet gives it (--num-systems defaults to the fleet's M) "
        "through the fleet's channel; writes NAME_fleet.toml, the fleet with each class's policy",
    )
    t.add_argument(
        "--class",
        dest="class_index",
        type=int,
        default=None,
        help="with --config: train only class I of the fleet (0-based, in order of first appearance)",
    )
    t.add_argument(
        "--init-range",
        type=float,
        default=None,
        help="episodes start uniform in [-R, R]^D (default 3; 0.2 for the cart-pole and the pendulum, "
        "near their upright)",
    )
    t.add_argument(
        "--gamma",
        type=float,
        default=0.9,
        help="the learner's discount (default 0.9, the paper's: ~10 slots; 0.99 spans the cart-pole's slow "
        "cart mode at 20 ms slots)",
    )
    t.add_argument(
        "--warm-start",
        choices=["auto", "none", "lqr"],
        default="auto",
        help="where the PPO actor starts: SB3's random weights (none) or fitted to each class's LQR law "
        "u = -K x_hat on the episodes it visits (lqr), which PPO then improves on; auto (default): lqr "
        "for the cart-pole and the pendulum (a random actor drops the pole), none otherwise",
    )
    t.add_argument(
        "--check",
        metavar="POLICY",
        help="train nothing: score POLICY (a .json path or a shipped name) on --config's fleet against each "
        "system's LQR gain and the shipped policies trained on its plants",
    )
    t.add_argument(
        "--scheduler",
        choices=NAMES["scheduler"],
        default="round_robin",
        help="with --check: the uplink scheduler of the scored runs (default round_robin)",
    )
    t.add_argument("--runs", type=int, default=20, help="with --check: runs per policy (default 20)")
    t.add_argument("--slots", type=int, default=1000, help="with --check: slots per run (default 1000)")
    t.add_argument(
        "--num-systems",
        help="train on what the simulator gives a controller: round robin over M systems (or M drawn per "
        "episode from LO-HI) through the paper's channel, the --predictor in between",
    )
    t.add_argument(
        "--predictor",
        choices=TRAINING_PREDICTORS,
        default="kalman",
        help="with --num-systems: the predictor between receptions (default kalman)",
    )
    t.add_argument(
        "--observation",
        choices=OBSERVATION_NAMES,
        default="state",
        help="what the policy observes: the state, then ln(AoI), then ln(1 + tr Sigma) (default state)",
    )
    t.add_argument("--horizon", type=int, help="episode length (default 50)")
    t.add_argument(
        "--start",
        choices=["uniform", "x0"],
        default="uniform",
        help="episodes start uniform in [-3, 3]^D or at the system's x0 (the simulation's start)",
    )
    t.add_argument("--name", help="file name of the policy (default: the objective)")
    t.add_argument("--seed", type=int, default=0, help="seed of the episodes and of the learner (default 0)")
    t.add_argument("--out", default="policies", help="output directory (default policies)")
    t.set_defaults(func=train)
    return t


#: Half-width of the uniform start of training episodes per plant: the cart-pole and the pendulum
#: start near their upright, where their linearization (and its LQR gain) holds; the others in
#: [-3, 3]^D, the shipped policies' range.
PLANT_INIT_RANGE: dict[str, float] = {"cart_pole": 0.2, "pendulum": 0.2}

#: The plants whose PPO actor ``--warm-start auto`` starts at their LQR law: a randomly
#: initialised actor lets the pole fall in its first episodes and PPO's 100-epoch runs do not
#: recover a controller that holds it (docs/own_plant.md).
PLANT_WARM_START: dict[str, str] = {"cart_pole": "lqr", "pendulum": "lqr"}

#: The pole's angle in the state of the plants that have one (docs/own_plant.md), and the angle
#: from upright past which ``train --check`` counts the pole as fallen: 0.5 rad, where sin(theta)
#: is 4% below theta, so the upright linearization the policies and predictors lean on no longer
#: describes the plant (LQR keeps the shipped cart-pole fleet's poles within 0.12 rad).
ANGLE_INDEX: dict[str, int] = {"cart_pole": 2, "pendulum": 0}
FALL_ANGLE = 0.5


def resolve_warm_start(choice: str, algo: str, policy: str, plant: str) -> str:
    """The warm start ``--warm-start choice`` gives a class of ``plant``: ``auto`` is the plant's
    entry of ``PLANT_WARM_START`` for a PPO MLP actor, ``none`` otherwise."""
    if choice != "auto":
        return choice
    return PLANT_WARM_START.get(plant, "none") if (algo, policy) == ("ppo", "mlp") else "none"


def _targets(args: argparse.Namespace) -> tuple[Any, list[tuple[int, Any]], list[int]]:
    """The scenario of ``--config`` (or None), the (class index, system) pairs to train, and each
    system's class index (empty without ``--config``)."""
    from .scenario import Scenario, SystemConfig

    if not args.config:
        if args.class_index is not None:
            raise InvalidInputError("invalid `--class`: it picks a class of --config's fleet; no --config was given")
        return None, [(0, SystemConfig(plant=args.plant or "linear"))], []
    scenario = Scenario.from_toml(Path(args.config))
    # A class is a plant with its weights: where its episodes start (x0, unless they start there)
    # and the policies already assigned do not split it.
    exclude = {"policies"} if args.start == "x0" else {"policies", "x0"}
    keys = [s.model_dump_json(exclude=exclude) for s in scenario.systems]
    order = list(dict.fromkeys(keys))
    class_of = [order.index(k) for k in keys]
    classes = [scenario.systems[keys.index(k)] for k in order]
    if args.class_index is None:
        return scenario, list(enumerate(classes)), class_of
    if not 0 <= args.class_index < len(classes):
        raise InvalidInputError(
            f"invalid `--class`: expected 0 to {len(classes) - 1} (the fleet of {args.config} has "
            f"{len(classes)} classes: {scenario.describe_fleet()}), got {args.class_index}"
        )
    return scenario, [(args.class_index, classes[args.class_index])], class_of


def _role(args: argparse.Namespace) -> str:
    """The role a trained policy plays in a method: ``classic``, ``aware`` (it observes more than
    the state, as ``V1+A``'s) or ``tail``."""
    if args.objective == "classic":
        return "classic"
    return "tail" if args.observation == "state" else "aware"


def check(args: argparse.Namespace) -> int:
    """``tailwncs train --check POLICY --config FLEET``: POLICY against each system's LQR gain and
    the shipped policies trained on the fleet's plants, on the fleet (``--scheduler``,
    ``--predictor``; ``--runs`` runs of ``--slots`` slots from ``--seed``), the mean cost with its
    95% interval over the runs that did not diverge, and how many diverged."""
    from .policy import ROLE_POLICIES
    from .scenario import Scenario
    from .sim import Method, simulate

    if not args.config:
        raise InvalidInputError("invalid `--check`: it scores a policy on a fleet; give the fleet with --config")
    _check_int("--runs", args.runs, 1)
    _check_int("--slots", args.slots, 1)
    scenario = Scenario.from_toml(Path(args.config))
    plants = list(dict.fromkeys(s.plant for s in scenario.systems))
    candidates = [args.check, "lqr"]
    for role in ("tail", "classic", "aware"):
        for plant in plants:
            shipped = ROLE_POLICIES[role].get(plant)
            if shipped is not None and shipped not in candidates:
                candidates.append(shipped)
    poles = [(m, ANGLE_INDEX[s.plant]) for m, s in enumerate(scenario.systems) if s.plant in ANGLE_INDEX]
    print(
        f"{args.check} on {scenario.describe_fleet()} (M={scenario.num_systems}, C={scenario.channels}), "
        f"{args.scheduler} + {args.predictor}, {args.runs} runs x {args.slots} slots, seed {args.seed}"
    )
    rows = []
    for policy in candidates:
        method = Method(args.scheduler, args.predictor, policy, name=policy)
        res = simulate(scenario, method, runs=args.runs, horizon=args.slots, seed=args.seed, trajectories=bool(poles))
        rows.append((policy, res.summary(), _fallen(res, poles)))
    lqr = rows[1][1]["total_cost"]
    width = max(len(p) for p, _, _ in rows)
    fell = f"  runs with a pole past {FALL_ANGLE} rad, per system" if poles else ""
    print(f"{'policy':<{width}}  {'cost':>11}  {'95% CI':>10}  {'/ LQR':>7}  diverged{fell}")
    for policy, s, fallen in rows:
        ratio = s["total_cost"] / lqr if lqr and math.isfinite(lqr) else math.nan
        falls = "  " + " ".join(str(f) for f in fallen) if poles else ""
        print(
            f"{policy:<{width}}  {s['total_cost']:>11.5g}  {s['total_cost_ci95']:>10.3g}  {ratio:>7.3f}  "
            f"{s['diverged_runs']}/{s['runs']}{falls}"
        )
    return 0


def _fallen(res: Any, poles: list[tuple[int, int]]) -> list[int]:
    """Per (system, angle index) of ``poles``: the runs of ``res`` in which that pole's angle left
    [-FALL_ANGLE, FALL_ANGLE] at some slot (a diverged run counts as fallen)."""
    counts = []
    for m, k in poles:
        n = 0
        for run in range(res.runs):
            x = res.trajectories[run]["x"][:, m, k]
            n += bool(res.diverged[run]) or not bool(np.all(np.abs(x[np.isfinite(x)]) <= FALL_ANGLE))
        counts.append(n)
    return counts


def parse_train_command(command: str) -> argparse.Namespace:
    """The arguments of a recorded ``tailwncs train ...`` command (a shipped policy's metadata)."""
    parser = argparse.ArgumentParser(prog="tailwncs")
    add_train_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(shlex.split(command)[1:])


def train(args: argparse.Namespace, command: str | None = None) -> int:
    """Runs ``tailwncs train`` with parsed ``args``; ``command`` is recorded in the policy's metadata."""
    cmd = command or portable_command(getattr(args, "argv", sys.argv[1:]))
    for option, value in (
        ("--epochs", args.epochs),
        ("--episodes-per-epoch", args.episodes_per_epoch),
        ("--n-envs", args.n_envs),
        ("--aoi-period", args.aoi_period),
    ):
        _check_int(option, value, 1)
    _check_int("--seed", args.seed, 0)
    try:
        hidden = tuple(int(h) for h in args.hidden.split(",") if h.strip())
    except ValueError:
        hidden = ()
    if not hidden or min(hidden) < 1:
        raise InvalidInputError(f"invalid `--hidden`: expected comma-separated layer widths >= 1, got {args.hidden!r}")
    if args.check is not None:
        return check(args)
    if args.warm_start == "lqr" and (args.algo != "ppo" or args.policy != "mlp"):
        raise InvalidInputError(
            f"invalid `--warm-start`: {args.warm_start} starts a PPO MLP actor; got --algo {args.algo} "
            f"--policy {args.policy}"
        )
    if args.algo == "enac":
        _require(("gymnasium",), "`train --algo enac`")
    else:
        _require(("gymnasium", "torch", "stable_baselines3"), f"`train --algo {args.algo}`")
    _writable_dir(args.out, "--out")
    if args.algo == "enac":
        from .rl.enac import train_gaussian

        # The authors' notebook: 30 epochs of 4 fits x 200 episodes on their RL mountain car.
        r = train_gaussian(
            objective=args.objective,
            epochs=args.epochs if args.epochs_given else 30,
            episodes_per_fit=args.episodes_per_epoch,
            seed=args.seed,
            out=args.out,
            command=cmd,
        )
        print(f"wrote {r.policy_path} and {r.log_path}; final mean discounted return {r.returns[-1]:.4g}")
        return 0
    from .rl.train import train as train_policy

    scenario, targets, class_of = _targets(args)
    cmd_base = cmd
    if args.num_systems:
        num_systems: int | tuple[int, int] | None = _num_systems(args.num_systems)
    elif scenario is not None and args.aoi_period == 1:
        # The information the fleet's controllers get: round robin over its M.
        num_systems = scenario.num_systems
        cmd_base = f"{cmd} --num-systems {num_systems}"
    else:
        num_systems = None
    horizon = args.horizon if args.horizon is not None else 50
    _check_int("--horizon", horizon, 1)
    base = args.name or args.objective
    paths: dict[int, Path] = {}
    for i, system in targets:
        if args.plant is not None:
            system = system.model_copy(update={"plant": args.plant})
        # A fleet of several classes gets one policy per class, each recording the command that
        # retrains it alone.
        several = len(set(class_of)) > 1
        name = f"{base}_c{i}" if several else base
        class_cmd = f"{cmd_base} --class {i}" if several and args.class_index is None else cmd_base
        init_range = args.init_range if args.init_range is not None else PLANT_INIT_RANGE.get(system.plant, 3.0)
        if not (math.isfinite(init_range) and init_range > 0):
            raise InvalidInputError(f"invalid `--init-range`: expected a finite value > 0, got {init_range!r}")
        init_state = system.matrices()[6] if args.start == "x0" else None
        warm_start = resolve_warm_start(args.warm_start, args.algo, args.policy, system.plant)
        r = train_policy(
            objective=args.objective,
            algo=args.algo,
            policy=args.policy,
            epochs=args.epochs,
            episodes_per_epoch=args.episodes_per_epoch,
            seed=args.seed,
            out=args.out,
            n_envs=args.n_envs,
            hidden=hidden,
            command=class_cmd,
            aoi_period=args.aoi_period,
            stale_observation=args.stale_observation,
            system=system,
            horizon=horizon,
            num_systems=num_systems,
            predictor=args.predictor,
            observation=args.observation,
            init_state=init_state,
            name=name,
            init_range=init_range,
            scenario=scenario if num_systems is not None else None,
            gamma=args.gamma,
            warm_start=warm_start,
        )
        paths[i] = r.policy_path
        print(f"wrote {r.policy_path} and {r.log_path}; final mean discounted return {r.returns[-1]:.4g}")
    if scenario is not None and args.class_index is None:
        role = _role(args)
        systems = [
            s.model_copy(update={"policies": {**(s.policies or {}), role: str(paths[c].resolve())}})
            for s, c in zip(scenario.systems, class_of, strict=True)
        ]
        fleet_path = Path(args.out) / f"{base}_fleet.toml"
        scenario.model_copy(update={"systems": systems}).to_toml(fleet_path)
        print(f"wrote {fleet_path}: the fleet with each class's {role!r} policy (simulate --config {fleet_path})")
    return 0
