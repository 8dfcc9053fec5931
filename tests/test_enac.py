"""eNAC trainer of the linear-Gaussian policy (tailwncs.rl.enac): the score against finite
differences, the least-squares and adaptive-step mathematics, reproducibility, a short training
on the authors' notebook env that improves the return, and the written policy in the simulator."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("gymnasium")

import tailwncs  # noqa: E402
from tailwncs.policy import gaussian_policy, load_policy  # noqa: E402
from tailwncs.reference.policy import sample_action  # noqa: E402
from tailwncs.rl.enac import (  # noqa: E402
    AUTHORS_SYSTEM,
    adaptive_step,
    evaluate_gaussian,
    grad_log_prob,
    log_prob,
    natural_gradient,
    train_gaussian,
)


def _random_case(rng: np.random.Generator, n: int, d: int, b: int) -> tuple[dict, np.ndarray, np.ndarray]:
    spec = gaussian_policy(rng.normal(size=(n, d)), rng.normal(size=(n, d)))
    xs = []
    while len(xs) < b:
        x = rng.uniform(-2, 2, size=d)
        # Keep |W_sigma x| away from 0: |.| has a kink there, where no derivative exists.
        if np.min(np.abs(spec["std"] @ x)) > 0.2:
            xs.append(x)
    x = np.array(xs)
    s = np.abs(x @ spec["std"].T) + 1e-6
    a = x @ spec["mean"].T + s * rng.normal(size=(b, n))
    return spec, x, a


@pytest.mark.parametrize(("n", "d"), [(1, 2), (2, 3)])
def test_grad_log_prob_matches_central_differences(n: int, d: int) -> None:
    # Central differences with h = 1e-6 err by the truncation h^2 / 6 |f'''| (~1e-12 x O(1e3)) plus
    # the round-off ~1e-16 |f| / h (~1e-9 absolute for |log pi| ~ 10). Against gradient entries of
    # order 1e-3 to 10 that is <= ~1e-6 relative (atol covers the smallest entries), while any
    # wrong term (a factor, a sign, a missing sign(W_sigma x)) errs at order 1.
    rng = np.random.default_rng(7)
    spec, x, a = _random_case(rng, n, d, 20)
    g = grad_log_prob(spec, x, a)
    assert g.shape == (20, 2 * n * d)
    theta = np.concatenate([spec["mean"].ravel(), spec["std"].ravel()])
    h = 1e-6
    fd = np.zeros_like(g)
    for k in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] -= h
        sp = gaussian_policy(tp[: n * d].reshape(n, d), tp[n * d :].reshape(n, d))
        sm = gaussian_policy(tm[: n * d].reshape(n, d), tm[n * d :].reshape(n, d))
        fd[:, k] = (log_prob(sp, x, a) - log_prob(sm, x, a)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8 * np.abs(g).max())
    # A single (state, action) pair gives the flat vector.
    np.testing.assert_allclose(grad_log_prob(spec, x[0], a[0]), g[0])


def test_log_prob_is_the_sampled_gaussian() -> None:
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(3)
    spec, x, a = _random_case(rng, 2, 3, 10)
    s = np.abs(x @ spec["std"].T) + 1e-6
    expected = stats.norm.logpdf(a, loc=x @ spec["mean"].T, scale=s).sum(axis=1)
    np.testing.assert_allclose(log_prob(spec, x, a), expected, rtol=1e-12)
    # The trainer's draw W_mu x + (|W_sigma x| + 1e-6) z is the reference's (before clipping).
    z = rng.normal(size=2)
    raw = x[0] @ spec["mean"].T + s[0] * z
    np.testing.assert_allclose(sample_action(spec, x[0], z, -1e9, 1e9), raw, rtol=1e-12)


def test_natural_gradient_and_adaptive_step() -> None:
    rng = np.random.default_rng(1)
    psi = rng.normal(size=(50, 4))
    w, v = np.array([0.5, -1.0, 2.0, 0.1]), -3.0
    # R exactly linear in [psi, 1]: the least squares recovers w; the baseline v is dropped.
    np.testing.assert_allclose(natural_gradient(psi, psi @ w + v), w, rtol=1e-10)
    theta = rng.normal(size=4)
    eps = 1e-2
    new = adaptive_step(theta, w, eps)
    step = new - theta
    # MushroomRL's AdaptiveOptimizer with g alone: step g / (2 lambda), length sqrt(eps) along g.
    assert np.linalg.norm(step) == pytest.approx(np.sqrt(eps), rel=1e-12)
    np.testing.assert_allclose(step / np.linalg.norm(step), w / np.linalg.norm(w), rtol=1e-12)
    assert np.isfinite(adaptive_step(theta, np.zeros(4), eps)).all()  # lambda floor: no 0 / 0


def test_same_seed_same_weights(tmp_path) -> None:
    kw = dict(objective="tail", epochs=2, fits_per_epoch=2, episodes_per_fit=50, eval_episodes=20, progress=False)
    a = train_gaussian(seed=5, out=tmp_path / "a", **kw)
    b = train_gaussian(seed=5, out=tmp_path / "b", **kw)
    c = train_gaussian(seed=6, out=tmp_path / "c", **kw)
    np.testing.assert_array_equal(a.spec["mean"], b.spec["mean"])
    np.testing.assert_array_equal(a.spec["std"], b.spec["std"])
    np.testing.assert_array_equal(a.returns, b.returns)
    assert not np.array_equal(a.spec["mean"], c.spec["mean"])


@pytest.mark.parametrize("objective", ["tail", "classic"])
def test_short_training_improves_the_return(tmp_path, objective: str) -> None:
    r = train_gaussian(objective=objective, epochs=3, seed=0, out=tmp_path, progress=False)
    assert r.returns.shape == (3,)
    init = gaussian_policy(np.zeros((1, 2)), np.full((1, 2), 0.25))
    # Common random numbers: both policies face the same initial states and normals.
    j0 = evaluate_gaussian(init, objective, episodes=200, seed=99).mean()
    j1 = evaluate_gaussian(r.spec, objective, episodes=200, seed=99).mean()
    assert j1 > j0 + 0.5 * abs(j0)  # the zero-mean policy lets the car run away
    meta = json.loads(r.policy_path.read_text())["meta"]
    assert meta["final_mean_discounted_return"] == pytest.approx(r.returns[-1])
    assert meta["final_mean_discounted_return"] > meta["initial_mean_discounted_return"]
    assert meta["system"]["tail"] == AUTHORS_SYSTEM.tail
    rows = r.log_path.read_text().splitlines()
    assert rows[0].split(",")[:2] == ["epoch", "mean_discounted_return"] and len(rows) == 4


def test_written_policy_loads_and_simulates(tmp_path) -> None:
    r = train_gaussian(objective="classic", epochs=1, fits_per_epoch=2, seed=0, out=tmp_path, progress=False)
    spec = load_policy(r.policy_path)
    assert spec["kind"] == "gaussian"
    np.testing.assert_array_equal(spec["mean"], r.spec["mean"])
    np.testing.assert_array_equal(spec["std"], r.spec["std"])
    command = json.loads(r.policy_path.read_text())["meta"]["command"]
    assert command.startswith("tailwncs.rl.enac.train_gaussian(") and command.endswith("out='DIR')")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["classic.json", "classic_returns.csv"]
    res = tailwncs.simulate(
        tailwncs.Scenario.authors(3),
        {"scheduler": "round_robin", "predictor": "none", "policy": str(r.policy_path)},
        runs=2,
        horizon=50,
        seed=0,
    )
    for cost in (res.stability_cost, res.control_cost, res.total_cost):
        assert np.all(np.isfinite(cost))
