"""Build the two MushroomRL eNAC agents that the authors' simulation scripts load.

The authors' scripts call ``Serializable.load(argv[1])`` and then only use
``agent.draw_action(state)``.  Their trained agents are not published, so this
script rebuilds MushroomRL 1.10.1 eNAC agents around a StateStdGaussianPolicy
with linear mean and std (no bias) and sets the policy weights to

* ``tail.msh``    -- the weights the authors' notebook logs after training
                     (python/tailwncs/data/policies/authors_tail.json);
* ``classic.msh`` -- our rebuild of the classic (quadratic cost) eNAC training
                     (python/tailwncs/data/policies/authors_classic.json).

Run it with the separate authors' venv (it needs mushroom-rl; PYTHON is that
venv's interpreter), from the repository root or anywhere else (the weights are
read from this repository, found from this file's location):

    PYTHON tools/authors_scripts/make_agents.py --out agents
"""

import argparse
import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
POLICIES = os.path.normpath(os.path.join(HERE, "..", "..", "python", "tailwncs", "data", "policies"))


def read_weights(name):
    with open(os.path.join(POLICIES, name)) as fh:
        d = json.load(fh)
    mean = np.asarray(d["mean"], dtype=float).ravel().tolist()
    std = np.asarray(d["std"], dtype=float).ravel().tolist()
    assert len(mean) == 2 and len(std) == 2, (name, mean, std)
    return mean, std


def build_agent(mean, std):
    from mushroom_rl.algorithms.policy_search import eNAC
    from mushroom_rl.approximators.parametric import LinearApproximator
    from mushroom_rl.approximators.regressor import Regressor
    from mushroom_rl.core import MDPInfo
    from mushroom_rl.policy import StateStdGaussianPolicy
    from mushroom_rl.utils import spaces
    from mushroom_rl.utils.optimizers import AdaptiveOptimizer

    observation_space = spaces.Box(low=np.array([-np.inf, -np.inf]), high=np.array([np.inf, np.inf]))
    action_space = spaces.Box(low=np.array([-10.0]), high=np.array([10.0]))
    mdp_info = MDPInfo(observation_space, action_space, gamma=0.9, horizon=50)

    approximator = Regressor(LinearApproximator, input_shape=(2,), output_shape=(1,))
    sigma = Regressor(LinearApproximator, input_shape=(2,), output_shape=(1,))
    policy = StateStdGaussianPolicy(approximator, sigma)
    policy.set_weights(np.array(list(mean) + list(std)))
    return eNAC(mdp_info, policy, optimizer=AdaptiveOptimizer(eps=1e-2))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="agents", help="folder for tail.msh and classic.msh (default: ./agents)")
    args = ap.parse_args()

    from mushroom_rl.core import Serializable

    os.makedirs(args.out, exist_ok=True)
    for fname, src in (("tail.msh", "authors_tail.json"), ("classic.msh", "authors_classic.json")):
        mean, std = read_weights(src)
        agent = build_agent(mean, std)
        path = os.path.join(args.out, fname)
        agent.save(path)

        loaded = Serializable.load(path)
        w = loaded.policy.get_weights()
        assert np.allclose(w, mean + std), (w, mean, std)
        a = loaded.draw_action(np.array([-1.5, 0.0]))
        a = np.asarray(a)
        assert a.shape == (1,), a.shape
        print(f"{path}: weights {w.tolist()}, draw_action([-1.5, 0]) = {a.tolist()} (mean {mean[0] * -1.5:.5f})")


if __name__ == "__main__":
    main()
