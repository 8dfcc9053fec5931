"""Episodic Natural Actor-Critic (eNAC) for the linear-Gaussian policy, numpy only.

This rebuilds the authors' MushroomRL training (their notebook's RL env "LQR2"): eNAC with
``AdaptiveOptimizer(eps)`` on a ``StateStdGaussianPolicy`` whose mean and standard deviation are
bias-free linear maps of the state. The policy is the core's ``gaussian`` kind,

    a ~ N(W_mu x, diag(s)^2),  s = |W_sigma x| + 1e-6,

and theta = (vec W_mu, vec W_sigma) (row-major, mean weights first, MushroomRL's order).

One fit (``PolicyGradient.fit`` then ``eNAC._compute_gradient`` in MushroomRL):

1. E episodes of ``horizon`` steps from x_0 ~ U(-init_range, init_range)^D, all E stepped at once
   by the Rust core (which clips the action to [u_min, u_max] and returns the stage cost); the
   score is taken at the sampled, unclipped action, as MushroomRL stores the agent's action.
2. Per episode e: psi_e = sum_t grad_theta log pi(a_t | x_t) and R_e = sum_t gamma^t r_t.
3. The natural gradient: least squares of [psi_e, 1] (w, v) = R_e over the episodes (the
   constant column is the critic's baseline, MushroomRL's ``psi_ext = 1`` when no critic
   features are given); g = w, the minimum-norm solution (MushroomRL: ``pinv(PSI) @ R``).
4. The adaptive step: eNAC passes the natural gradient alone, so MushroomRL's
   ``AdaptiveOptimizer`` uses g for both the gradient and the natural gradient:
   lambda = max(sqrt(g.g / (4 eps)), 1e-8), theta <- theta + g / (2 lambda), i.e. a step of
   Euclidean length sqrt(eps) along g.

After ``fits_per_epoch`` fits an epoch ends with an evaluation of the (stochastic) policy on
``eval_episodes`` fresh episodes: J = their mean discounted return, logged to CSV.

The one deliberate difference from MushroomRL: its ``StateStdGaussianPolicy`` has variance
(W_sigma x)^2 + 1e-6 while the core samples with standard deviation |W_sigma x| + 1e-6; the
score here is that of the distribution actually sampled (the two agree unless |W_sigma x| is
of order 1e-3 or less).
"""

from __future__ import annotations

import csv
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from .._command import OUT_PLACEHOLDER
from ..errors import InvalidInputError
from ..policy import GAUSSIAN_STD_EPS, PolicySpec, gaussian_policy, to_json
from ..scenario import SystemConfig
from .env import OBJECTIVES, _Plant
from .train import TrainResult

__all__ = [
    "AUTHORS_SYSTEM",
    "adaptive_step",
    "evaluate_gaussian",
    "grad_log_prob",
    "log_prob",
    "natural_gradient",
    "rollout",
    "train_gaussian",
]

#: The mountain car of the authors' notebook (their RL env "LQR2"): gravity 0.0025, no plant
#: noise, the position-only tail indicator with eta = [0.1, 0.1].
AUTHORS_SYSTEM = SystemConfig(plant="mountain_car", alpha=0.0025, b=3.0, noise_var=0.0, tail="position")


def _weights(spec: PolicySpec) -> tuple[np.ndarray, np.ndarray]:
    mu = np.atleast_2d(np.asarray(spec["mean"], dtype=np.float64))
    sd = np.atleast_2d(np.asarray(spec["std"], dtype=np.float64))
    if mu.shape != sd.shape:
        raise InvalidInputError(f"invalid `std`: expected the shape of `mean` {mu.shape}, got {sd.shape}")
    return mu, sd


def _batch(spec: PolicySpec, x: Any, a: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    mu, sd = _weights(spec)
    n, d = mu.shape
    xa = np.asarray(x, dtype=np.float64)
    aa = np.asarray(a, dtype=np.float64)
    single = xa.ndim == 1
    xa = xa.reshape(-1, d)
    aa = aa.reshape(-1, n)
    if xa.shape[0] != aa.shape[0]:
        raise InvalidInputError(f"invalid `a`: expected {xa.shape[0]} actions of {n}, got shape {aa.shape}")
    return mu, sd, xa, aa, single


def log_prob(spec: PolicySpec, x: Any, a: Any) -> np.ndarray:
    """log pi(a | x) of the Gaussian policy at states ``x`` (B, D) and actions ``a`` (B, N)
    (or a single (D,), (N,) pair, giving a scalar)."""
    mu, sd, xa, aa, single = _batch(spec, x, a)
    s = np.abs(xa @ sd.T) + GAUSSIAN_STD_EPS
    delta = aa - xa @ mu.T
    lp = np.sum(-0.5 * np.log(2.0 * np.pi) - np.log(s) - 0.5 * (delta / s) ** 2, axis=1)
    return lp[0] if single else lp


def grad_log_prob(spec: PolicySpec, x: Any, a: Any) -> np.ndarray:
    """grad_theta log pi(a | x), theta = (vec W_mu, vec W_sigma) row-major: shape (B, 2 N D) for
    states (B, D) and actions (B, N), or (2 N D,) for a single pair.

    With delta = a - W_mu x and s = |W_sigma x| + 1e-6 (per action dimension i):
    d/dW_mu[i, j] = delta_i / s_i^2 x_j and d/dW_sigma[i, j] = (delta_i^2 - s_i^2) / s_i^3
    sign(W_sigma x)_i x_j (sign 0 at the kink W_sigma x = 0, a subgradient)."""
    mu, sd, xa, aa, single = _batch(spec, x, a)
    lin = xa @ sd.T
    s = np.abs(lin) + GAUSSIAN_STD_EPS
    delta = aa - xa @ mu.T
    c_mu = delta / s**2
    c_sd = (delta**2 - s**2) / s**3 * np.sign(lin)
    b = xa.shape[0]
    g = np.concatenate(
        [(c_mu[:, :, None] * xa[:, None, :]).reshape(b, -1), (c_sd[:, :, None] * xa[:, None, :]).reshape(b, -1)],
        axis=1,
    )
    return g[0] if single else g


def rollout(
    plant: _Plant,
    spec: PolicySpec,
    episodes: int,
    rng: np.random.Generator,
    horizon: int = 50,
    discount: float = 0.9,
    init_range: float = 3.0,
    with_scores: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``episodes`` episodes stepped together (one core call per time step).

    Draws from ``rng``, in this order: x_0 (E, D) uniform, then per step the action normals
    (E, N) and the plant normals (E, D). Returns the discounted returns (E,), the undiscounted
    returns (E,) and, if ``with_scores``, psi (E, 2 N D) = the summed scores of the episodes."""
    mu, sd = _weights(spec)
    n, d = mu.shape
    if (plant.n, plant.d) != (n, d):
        raise InvalidInputError(f"invalid policy: expected weights of shape ({plant.n}, {plant.d}), got {mu.shape}")
    x = rng.uniform(-init_range, init_range, size=(episodes, d))
    disc = np.zeros(episodes)
    ret = np.zeros(episodes)
    psi = np.zeros((episodes, 2 * n * d)) if with_scores else None
    df = 1.0
    for _ in range(horizon):
        zeta = rng.standard_normal((episodes, n))
        z = rng.standard_normal((episodes, d))
        a = x @ mu.T + (np.abs(x @ sd.T) + GAUSSIAN_STD_EPS) * zeta
        if psi is not None:
            psi += grad_log_prob(spec, x, a)
        x, stab, ctrl = plant.step(x, a, z)
        r = -(stab + ctrl)
        disc += df * r
        ret += r
        df *= discount
    return disc, ret, psi


def natural_gradient(psi: np.ndarray, returns: np.ndarray) -> np.ndarray:
    """eNAC's natural gradient w: the minimum-norm least-squares solution of
    [psi, 1] (w, v) = R (v: the constant baseline), MushroomRL's ``pinv(PSI) @ R``."""
    psi_ext = np.concatenate([psi, np.ones((psi.shape[0], 1))], axis=1)
    w_v, *_ = np.linalg.lstsq(psi_ext, returns, rcond=None)
    return w_v[: psi.shape[1]]


def adaptive_step(theta: np.ndarray, nat_grad: np.ndarray, eps: float) -> np.ndarray:
    """MushroomRL's ``AdaptiveOptimizer(eps)`` given the natural gradient g alone: theta + g / (2
    lambda) with lambda = max(sqrt(g.g / (4 eps)), 1e-8)."""
    lam = max(float(np.sqrt(nat_grad @ nat_grad / (4.0 * eps))), 1e-8)
    return theta + nat_grad / (2.0 * lam)


def evaluate_gaussian(
    spec: PolicySpec,
    objective: str = "tail",
    episodes: int = 200,
    seed: int | np.random.Generator = 0,
    system: SystemConfig | None = None,
    horizon: int = 50,
    discount: float = 0.9,
    init_range: float = 3.0,
    u_max: float = 10.0,
) -> np.ndarray:
    """Discounted returns (``episodes``,) of the stochastic policy ``spec`` on the notebook's env
    (``system`` default :data:`AUTHORS_SYSTEM`); ``seed`` an int or a generator."""
    plant = _Plant(system or AUTHORS_SYSTEM, objective, -u_max, u_max)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return rollout(plant, spec, episodes, rng, horizon, discount, init_range, with_scores=False)[0]


def _spec(theta: np.ndarray, n: int, d: int) -> PolicySpec:
    k = n * d
    return gaussian_policy(theta[:k].reshape(n, d), theta[k:].reshape(n, d))


def train_gaussian(
    objective: str = "tail",
    epochs: int = 30,
    fits_per_epoch: int = 4,
    episodes_per_fit: int = 200,
    eval_episodes: int = 200,
    eps: float = 1e-2,
    init_std: float = 0.25,
    seed: int = 0,
    system: SystemConfig | None = None,
    horizon: int = 50,
    discount: float = 0.9,
    init_range: float = 3.0,
    u_max: float = 10.0,
    out: str | Path = "policies",
    progress: bool = True,
    command: str | None = None,
) -> TrainResult:
    """Train the linear-Gaussian policy with eNAC (module docstring) on the ``objective`` cost and
    write ``{objective}.json`` (weights and ``meta``: the settings and the call, with ``out='DIR'``
    for the output directory, unless ``command`` gives it) and ``{objective}_returns.csv`` (per
    epoch: the evaluation's mean, std and undiscounted mean return) to ``out``.

    W_mu starts at 0 and every entry of W_sigma at ``init_std``. Randomness: the children of
    ``numpy.random.default_rng(seed)``: the first draws the training episodes, the second the
    evaluations (so the training does not depend on ``eval_episodes``)."""
    if objective not in OBJECTIVES:
        raise InvalidInputError(f"invalid `objective`: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
    for name, v in (
        ("epochs", epochs),
        ("fits_per_epoch", fits_per_epoch),
        ("episodes_per_fit", episodes_per_fit),
        ("eval_episodes", eval_episodes),
        ("horizon", horizon),
    ):
        if v < 1:
            raise InvalidInputError(f"invalid `{name}`: expected >= 1, got {v}")
    if not eps > 0:
        raise InvalidInputError(f"invalid `eps`: expected > 0, got {eps}")
    if not u_max > 0:
        raise InvalidInputError(f"invalid `u_max`: expected > 0, got {u_max}")
    system = system or AUTHORS_SYSTEM
    plant = _Plant(system, objective, -u_max, u_max)
    n, d = plant.n, plant.d
    theta = np.concatenate([np.zeros(n * d), np.full(n * d, float(init_std))])
    train_rng, eval_rng = np.random.default_rng(seed).spawn(2)
    settings: dict[str, Any] = {
        "objective": objective,
        "epochs": epochs,
        "fits_per_epoch": fits_per_epoch,
        "episodes_per_fit": episodes_per_fit,
        "eval_episodes": eval_episodes,
        "eps": eps,
        "init_std": init_std,
        "seed": seed,
        "horizon": horizon,
        "discount": discount,
        "init_range": init_range,
        "u_max": u_max,
    }
    if command is None:
        args = ", ".join(f"{k}={v!r}" for k, v in settings.items())
        sys_arg = "" if system == AUTHORS_SYSTEM else ", system=SystemConfig(...)"
        # The output directory is the machine's own: a placeholder, as ``tailwncs train`` records.
        command = f"tailwncs.rl.enac.train_gaussian({args}{sys_arg}, out={OUT_PLACEHOLDER!r})"

    def evaluate(spec: PolicySpec) -> tuple[np.ndarray, np.ndarray]:
        disc, ret, _ = rollout(plant, spec, eval_episodes, eval_rng, horizon, discount, init_range, False)
        return disc, ret

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    log_path = out / f"{objective}_returns.csv"
    initial_j = float(evaluate(_spec(theta, n, d))[0].mean())
    returns: list[float] = []
    if progress:
        from ..progress import progress_bar

        bar_cm: Any = progress_bar(f"train {objective} (eNAC, gaussian)", epochs)
    else:
        bar_cm = nullcontext(lambda n=1: None)
    with log_path.open("w", newline="") as fh, bar_cm as bar:
        writer = csv.writer(fh)
        writer.writerow(["epoch", "mean_discounted_return", "std_discounted_return", "mean_return", "episodes"])
        for epoch in range(1, epochs + 1):
            for _ in range(fits_per_epoch):
                spec = _spec(theta, n, d)
                disc, _, psi = rollout(plant, spec, episodes_per_fit, train_rng, horizon, discount, init_range)
                assert psi is not None
                g = natural_gradient(psi, disc)
                if not np.all(np.isfinite(g)):
                    raise FloatingPointError(f"eNAC: non-finite natural gradient at epoch {epoch}")
                theta = adaptive_step(theta, g, eps)
            disc, ret = evaluate(_spec(theta, n, d))
            returns.append(float(disc.mean()))
            writer.writerow([epoch, disc.mean(), disc.std(), ret.mean(), len(disc)])
            fh.flush()  # an interrupted run keeps every epoch logged so far
            bar(1)
    spec = _spec(theta, n, d)
    meta: dict[str, Any] = {
        "source": "tailwncs.rl.enac: episodic Natural Actor-Critic (MushroomRL eNAC with AdaptiveOptimizer, "
        "rebuilt in numpy) on the linear-Gaussian policy",
        "policy": "StateStdGaussianPolicy with linear mean and std, no bias: u ~ N(W_mu x, diag(|W_sigma x| + 1e-6)^2)",
        "command": command,
        **settings,
        "system": system.model_dump(mode="json", exclude_none=True),
        "initial_mean_discounted_return": initial_j,
        "final_mean_discounted_return": returns[-1],
    }
    policy_path = out / f"{objective}.json"
    policy_path.write_text(to_json(spec, meta))
    return TrainResult(policy_path, log_path, np.array(returns), spec)
