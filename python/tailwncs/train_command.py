"""The ``tailwncs train`` command: its arguments and what it runs. Below the command line, so that
``reproduce --retrain`` reruns the shipped policies' recorded commands without importing the CLI.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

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
    t.add_argument("--config", help="a scenario TOML whose (identical) systems give the plant")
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
    from .scenario import Scenario, SystemConfig

    if args.config:
        fleet = Scenario.from_toml(Path(args.config)).systems
        if any(sc != fleet[0] for sc in fleet[1:]):
            raise InvalidInputError(
                f"invalid `--config`: expected a scenario whose systems are identical (one policy is trained "
                f"for one plant), got {len(fleet)} differing systems in {args.config}"
            )
        system = fleet[0]
        if args.plant is not None:
            system = system.model_copy(update={"plant": args.plant})
    else:
        system = SystemConfig(plant=args.plant or "linear")
    num_systems = _num_systems(args.num_systems) if args.num_systems else None
    horizon = args.horizon if args.horizon is not None else 50
    _check_int("--horizon", horizon, 1)
    init_state = system.matrices()[6] if args.start == "x0" else None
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
        command=cmd,
        aoi_period=args.aoi_period,
        stale_observation=args.stale_observation,
        system=system,
        horizon=horizon,
        num_systems=num_systems,
        predictor=args.predictor,
        observation=args.observation,
        init_state=init_state,
        name=args.name,
    )
    print(f"wrote {r.policy_path} and {r.log_path}; final mean discounted return {r.returns[-1]:.4g}")
    return 0
