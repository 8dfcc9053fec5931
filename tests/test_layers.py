"""The house's floors: no import circle in the Rust core or in the Python package, no component
of the core imports the driver (``sim.rs``), nothing imports the command line, shipped code
imports nothing from the numpy reference, and every list of names on the Python side is the
core's.

The imports are parsed from the sources (``use crate::..`` and ``crate::..`` paths in Rust, every
``import`` statement in Python, lazy ones inside functions included), so a new module that closes
a circle fails here, whatever imports first at run time.
"""

from __future__ import annotations

import ast
import re
import typing
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "crates" / "tailcore" / "src"
PACKAGE = ROOT / "python" / "tailwncs"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected component with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


# --- the Rust core ---------------------------------------------------------------------------------

_CRATE_PATH = re.compile(r"\bcrate::([a-z_][a-z0-9_]*)")
_USE_CRATE_GROUP = re.compile(r"\buse\s+crate::\{([^;]*)\};", re.S)


def _strip_rust_comments(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    return "\n".join(line.split("//", 1)[0] for line in src.splitlines())


def _core_graph() -> dict[str, set[str]]:
    """Top-level module -> the top-level modules its files name through ``crate::``."""
    graph: dict[str, set[str]] = {}
    for path in CORE.rglob("*.rs"):
        rel = path.relative_to(CORE)
        module = rel.parts[0].removesuffix(".rs")
        if module == "lib":
            continue
        src = _strip_rust_comments(path.read_text())
        # Tests may reach anywhere: only the module's own code counts.
        src = src.split("#[cfg(test)]", 1)[0]
        used = set(_CRATE_PATH.findall(src))
        for group in _USE_CRATE_GROUP.findall(src):
            used |= set(re.findall(r"(?:^|[{,\s])([a-z_][a-z0-9_]*)::", group))
            used |= {t.strip() for t in group.split(",") if re.fullmatch(r"\s*[a-z_][a-z0-9_]*\s*", t)}
        used -= {module, "error", "dispatch_dims"}  # error is the floor of every module
        graph.setdefault(module, set()).update(used)
    return graph


def test_core_has_no_import_circle() -> None:
    graph = _core_graph()
    assert {"config", "sim", "slot", "predictor", "scheduler"} <= set(graph)
    assert _cycles(graph) == []


def test_no_core_component_imports_the_driver() -> None:
    graph = _core_graph()
    importers = sorted(m for m, uses in graph.items() if "sim" in uses)
    assert importers == []
    # The configuration is the bottom floor: it names no component, no loop and no driver.
    assert not graph["config"] & {"sim", "slot", "sched_env", "predictor", "scheduler", "prepared"}


def test_core_graph_sees_a_planted_circle(tmp_path: Path) -> None:
    """The parser reads the forms the core uses (a path, a grouped ``use``)."""
    src = "use crate::{slot::RunState, config};\nfn f() { crate::sim::simulate(); }\n"
    used = set(_CRATE_PATH.findall(src))
    for group in _USE_CRATE_GROUP.findall(src):
        used |= set(re.findall(r"(?:^|[{,\s])([a-z_][a-z0-9_]*)::", group))
        used |= {t.strip() for t in group.split(",") if re.fullmatch(r"\s*[a-z_][a-z0-9_]*\s*", t)}
    assert used == {"slot", "config", "sim"}


# --- the Python package ----------------------------------------------------------------------------


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _python_modules() -> dict[str, Path]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    modules["tailwncs._tailcore"] = PACKAGE / "_tailcore.pyi"  # the extension: a leaf
    return modules


def _python_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (any statement, at any depth)."""
    modules = _python_modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        if path.suffix != ".py":
            continue
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                # `from pkg import sub` imports the submodule when there is one.
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        # A package's modules import it for its __init__ only when they name one of its attributes;
        # importing a submodule runs the package first, which is no dependency on it.
        graph[name] = deps
    return graph


def test_python_package_has_no_import_circle() -> None:
    graph = _python_graph()
    assert "tailwncs.cli" in graph and "tailwncs.experiments.sweep" in graph
    assert _cycles(graph) == []


def test_nothing_imports_the_command_line() -> None:
    graph = _python_graph()
    assert sorted(m for m, deps in graph.items() if "tailwncs.cli" in deps and m != "tailwncs.__main__") == []


def test_shipped_code_imports_nothing_from_the_reference() -> None:
    """The numpy reference is for the tests: no module outside it imports it (issue 28)."""
    graph = _python_graph()
    ref = "tailwncs.reference"
    inside = {m for m in graph if m == ref or m.startswith(ref + ".")}
    assert len(inside) > 5  # the parser sees the reference's modules
    importers = {m: sorted(d & inside) for m, d in graph.items() if m not in inside and d & inside}
    assert importers == {}


# --- names from the core ---------------------------------------------------------------------------


def test_python_lists_are_the_cores_names() -> None:
    import tailwncs
    from tailwncs import _tailcore, cli, names, policy, sim
    from tailwncs.experiments import leaderboard
    from tailwncs.scenario import Scenario, SystemConfig

    core = dict(_tailcore.names())
    assert names.SCHEDULERS == tuple(core["scheduler"]) == sim.SCHEDULERS
    assert "external" not in names.SCHEDULERS  # the scheduling environment's, never a simulation's
    assert names.PREDICTORS == tuple(core["predictor"]) == sim.PREDICTORS
    assert tuple(policy.OBSERVATIONS) == tuple(core["observation"])
    assert list(policy.OBSERVATIONS.values()) == list(range(len(core["observation"])))
    assert set(leaderboard.HAND_RULES) | {"learned"} == set(names.SCHEDULERS)
    assert set(leaderboard.LEADERBOARD_PREDICTORS) <= set(names.PREDICTORS)
    assert names.TRAINING_PREDICTORS == tuple(core["training_predictor"])
    assert set(names.TRAINING_PREDICTORS) <= set(names.PREDICTORS)
    for scheduler in names.SCHEDULERS:  # every core scheduler is a valid method's
        sim.Method(scheduler, "none", "zero")
    for predictor in names.PREDICTORS:
        sim.Method("round_robin", predictor, "zero")

    # The scenario's typed fields accept exactly the core's names.
    fields = {**Scenario.model_fields, **SystemConfig.model_fields}
    for field, kind in [
        ("plant", "plant"),
        ("tail", "tail"),
        ("channel", "channel"),
        ("power", "power"),
        ("gpr_kernel", "gpr_kernel"),
        ("gpr_data", "gpr_data"),
        ("gpr_hyper", "gpr_hyper"),
        ("gpr_target", "gpr_target"),
        ("arima_data", "arima_data"),
        ("receiver", "receiver"),
    ]:
        assert set(typing.get_args(fields[field].annotation)) == set(core[kind]), field

    # The command line's choices are the same lists.
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    opts = {a.dest: a for a in sub["simulate"]._actions}
    assert tuple(opts["scheduler"].choices) == names.SCHEDULERS
    assert tuple(opts["predictor"].choices) == names.PREDICTORS
    assert all(m in opts["method"].help for m in sim.METHODS)
    from tailwncs.experiments.executors import EXECUTORS

    for command in ("reproduce", "ablate", "sweep"):
        assert tuple(next(a for a in sub[command]._actions if a.dest == "executor").choices) == EXECUTORS
    train = {a.dest: a for a in sub["train"]._actions}
    assert tuple(train["observation"].choices) == tuple(core["observation"])
    assert tailwncs.names.LIMITS["age_bins"] == 30


def test_python_limits_are_the_cores() -> None:
    from tailwncs import _tailcore, names, sim

    core = dict(_tailcore.limits())
    assert names.LIMITS == core
    assert sim.PLANT_SLOT_LIMIT == core["plant_slots"] and sim.MEMORY_LIMIT_BYTES == core["memory_bytes"]
    assert sim.SHADOW_LIMIT == core["shadow_predictors"] and names.AGE_BINS == core["age_bins"]


@pytest.mark.parametrize(
    ("kind", "path"),
    [
        ("scheduler", ("scheduler", "kind")),
        ("predictor", ("predictor", "kind")),
        ("channel", ("channel", "kind")),
        ("gpr_kernel", ("predictor", "gpr", "kernel")),
        ("receiver", ("channel", "receiver")),
        ("plant", ("systems", 1, "plant", "model")),
    ],
)
def test_an_unknown_name_lists_the_core_table(kind: str, path: tuple) -> None:
    """The core's own error for an unknown name, at the typed boundary, names the field's path
    and lists the core's table (the bindings add nothing)."""
    import tailwncs
    from tailwncs import _tailcore
    from tailwncs.sim import build_config, core_input

    cfg, _ = core_input(build_config(tailwncs.Scenario.paper(2, plant="linear"), "V1", runs=1, horizon=5, seed=0))
    node = cfg
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = "no_such_kind"
    with pytest.raises(tailwncs.UnknownComponentError) as err:
        _tailcore.simulate(cfg)
    msg = str(err.value)
    where = ".".join(str(p) for p in path).replace(".1.", "[1].")
    assert f"`{where}`" in msg and "no_such_kind" in msg
    for name in dict(_tailcore.names())[kind]:
        assert f"'{name}'" in msg
