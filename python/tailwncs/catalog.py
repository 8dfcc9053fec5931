"""What the package runs, as rows: every method preset with its components, and every shipped
policy and scheduler with the metadata its file records (``tailwncs methods``, ``tailwncs
policies``).

The rows are read from the one source of each fact: the presets from :data:`tailwncs.sim.METHODS`,
the policies' metadata from the ``meta`` inside each shipped ``.json`` (the package's rule: one
metadata source per policy), the policies a method's ``tail`` / ``classic`` / ``aware`` run from
:func:`tailwncs.sim.scenario_policy` on the scenario presets.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

from .scenario import Scenario
from .sim import METHODS, SHIPPED_SCHEDULER, scenario_policy

#: The policies computed, not shipped: (name, kind, plant, what it is).
BUILT_IN_POLICIES = (
    ("lqr", "linear", "each system's own model (A, B)", "u = -K x, K the DARE gain of each system's (A, B, Q, Y)"),
    ("zero", "zero", "any", "u = 0"),
)

#: The columns of :func:`method_rows` and their titles.
METHOD_COLUMNS = {
    "method": "method",
    "scheduler": "scheduler",
    "predictor": "predictor",
    "policy": "policy",
    "paper": "policy in paper",
    "linear": "policy in paper (linear)",
    "authors": "policy in authors",
}

#: The columns of :func:`policy_rows`, in order.
POLICY_COLUMNS = ("name", "kind", "plant", "observation", "predictor", "age process or family", "command")


def policies_dir() -> Path:
    """The directory of the shipped policies and schedulers (``tailwncs/data/policies``)."""
    return Path(str(resources.files("tailwncs") / "data" / "policies"))


def method_rows() -> list[dict[str, str]]:
    """Every preset of :data:`tailwncs.METHODS`: its scheduler (``learned`` runs the shipped
    scorer), predictor and policy, and the policy that name runs in ``Scenario.paper`` (the
    mountain car), ``Scenario.paper(plant="linear")`` and ``Scenario.authors``."""
    settings = {"paper": Scenario.paper(1), "linear": Scenario.paper(1, plant="linear"), "authors": Scenario.authors(1)}
    rows = []
    for name, m in METHODS.items():
        policy = m.policy if isinstance(m.policy, str) else str(m.policy.get("kind", "custom"))
        row = {"method": name, "scheduler": m.scheduler_kind, "predictor": m.predictor, "policy": policy}
        for setting, scenario in settings.items():
            row[setting] = scenario_policy(scenario, policy)
        rows.append(row)
    return rows


def _text(value: Any) -> str:
    if value is None:
        return "not recorded"
    if isinstance(value, str):
        return value
    return json.dumps(value)


def policy_rows() -> list[dict[str, str]]:
    """Every shipped policy and scheduler file (``tailwncs/data/policies/*.json``, by name) with
    the metadata its ``meta`` records, then the built-in ``lqr`` and ``zero``. A field the file
    does not record reads ``not recorded``; a file without a training command (the authors'
    published weights) gives its ``source`` instead."""
    rows = []
    for path in sorted(policies_dir().glob("*.json")):
        data = json.loads(path.read_text())
        meta = data.get("meta") or {}
        command = meta.get("command")
        if command is None and "source" in meta:
            command = f"none (source: {meta['source']})"
        # A policy is trained under an age process, a scheduler on a family of fleets.
        age = meta.get("family") if data.get("kind") == "scorer" else meta.get("age_process")
        kind = str(data.get("kind"))
        if path.stem == SHIPPED_SCHEDULER:
            kind += " (the `learned` scheduler)"
        rows.append(
            {
                "name": path.stem,
                "kind": kind,
                "plant": _text(meta.get("plant")),
                "observation": _text(meta.get("observation")),
                "predictor": _text(meta.get("predictor")),
                "age process or family": _text(age),
                "command": _text(command),
            }
        )
    for name, kind, plant, what in BUILT_IN_POLICIES:
        rows.append(
            {
                "name": name,
                "kind": kind,
                "plant": plant,
                "observation": "state",
                "predictor": "any (acts on the state the controller has)",
                "age process or family": "none (not trained)",
                "command": f"none: {what}",
            }
        )
    return rows
