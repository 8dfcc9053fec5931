"""The scripts in ``examples/`` run end to end at a small size and write what they say; the
``python -m tailwncs`` entry point and ``tailwncs --version``."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import re
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

import tailwncs
from tailwncs.cli import main as cli_main
from tailwncs.sim import Method

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _load(name: str) -> ModuleType:
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"tailwncs_example_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def no_out(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[], Path]]:
    """An example run without ``--out``, from an empty working directory, its temporary
    directories made under ``tmp_path``: gives the function returning the one output directory
    the example made, and checks afterwards that it wrote nothing into the working directory nor
    into ``examples/``."""
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    before = sorted(EXAMPLES.iterdir())

    def made() -> Path:
        (out,) = tmp.glob("tailwncs-*")
        return out

    yield made
    assert list(cwd.iterdir()) == []
    assert sorted(EXAMPLES.iterdir()) == before


def _is_png(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 1000 and path.read_bytes()[:8] == PNG_MAGIC


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_every_example_has_a_docstring_and_main() -> None:
    scripts = sorted(p.stem for p in EXAMPLES.glob("*.py"))
    assert scripts == [
        "authors_vs_paper",
        "from_python_control",
        "heterogeneous_fleet",
        "python_scheduler",
        "simulate_and_plot",
        "small_sweep",
        "train_and_simulate",
    ]
    for name in scripts:
        module = _load(name)
        assert module.__doc__ and len(module.__doc__.strip()) > 80, name
        assert callable(module.main), name


def test_the_examples_page_includes_every_example() -> None:
    """docs/examples.md shows each script and fleet.toml verbatim (pymdownx.snippets lines)."""
    page = (ROOT / "docs" / "examples.md").read_text()
    included = set(re.findall(r'^--8<-- "([^"]+)"$', page, flags=re.MULTILINE))
    assert included == {p.name for p in EXAMPLES.iterdir() if p.suffix in (".py", ".toml")}


def test_simulate_and_plot(no_out: Callable[[], Path], capsys: pytest.CaptureFixture[str]) -> None:
    out = _load("simulate_and_plot").main(["--runs", "2", "--horizon", "60"])
    assert out["figure"] == no_out() / "trajectory.png" and _is_png(out["figure"])
    assert out["summary"]["method"] == "Full" and out["summary"]["runs"] == 2
    printed = capsys.readouterr().out
    assert "total_cost" in printed and "trajectory.png" in printed


def test_heterogeneous_fleet(no_out: Callable[[], Path]) -> None:
    rows = _load("heterogeneous_fleet").main(["--runs", "2", "--horizon", "60"])
    scenario = tailwncs.Scenario.from_toml(EXAMPLES / "fleet.toml")
    assert len(rows) == scenario.num_systems >= 3
    assert len({(s.plant, s.alpha, s.A is not None, tuple(s.x0 or ())) for s in scenario.systems}) == len(rows)
    stored = _csv(no_out() / "per_system.csv")
    assert [int(r["system"]) for r in stored] == list(range(len(rows)))
    for r in stored:
        assert float(r["V1_total_cost"]) > 0 and float(r["Full+_total_cost"]) > 0


def test_cartpole_fleet() -> None:
    """examples/cartpole_fleet.toml: two classes of cart-poles; with a predictor under LQR every
    pole stays up (|angle| < 0.2 rad) over 300 slots."""
    scenario = tailwncs.Scenario.from_toml(EXAMPLES / "cartpole_fleet.toml")
    assert {s.plant for s in scenario.systems} == {"cart_pole"} and len(scenario.fleet_classes()) == 4
    assert scenario.state_dim == 4 and scenario.dt == 0.02
    for predictor in ("kalman", "ekf"):
        method = Method("max_age", predictor, "lqr")
        res = tailwncs.simulate(scenario, method, runs=2, horizon=300, seed=0, trajectories=[0])
        assert not res.diverged.any()
        assert np.abs(res.trajectories[0]["x"][..., 2]).max() < 0.2


def test_train_and_simulate(no_out: Callable[[], Path]) -> None:
    out = _load("train_and_simulate").main(["--epochs", "2", "--episodes", "20", "--runs", "2", "--horizon", "60"])
    assert out["policy"] == no_out() / "policies" / "tail.json" and out["policy"].is_file()
    assert len(_csv(out["log"])) == 2
    assert _is_png(out["figure"])
    for s in out["summaries"].values():
        assert math.isfinite(s["total_cost"]) and s["runs"] == 2
    assert str(out["policy"]) in out["summaries"]["trained"]["method"]


def test_small_sweep(tmp_path: Path) -> None:
    # A directory the user gives (the other examples run without one), so the second run resumes.
    args = ["--systems", "2", "3", "--runs", "2", "--horizon", "40", "--out", str(tmp_path)]
    rows = _load("small_sweep").main(args)
    assert sorted((r["method"], r["num_systems"]) for r in rows) == [("Full", 2), ("Full", 3), ("V1", 2), ("V1", 3)]
    assert _is_png(tmp_path / "sweep_total_cost.png")
    assert list((tmp_path / "sweep-store").glob("part-*.parquet"))
    again = _load("small_sweep").main(args)  # resumed from the store: the same rows
    assert [r["total_cost"] for r in again] == [r["total_cost"] for r in rows]


def test_python_scheduler(no_out: Callable[[], Path]) -> None:
    """The Python max-age makes the built-in's decisions (the script checks it slot by slot and
    exits otherwise) on two channels, and gives its costs."""
    out = _load("python_scheduler").main(["--runs", "2", "--horizon", "50"])
    assert out["max_age"] == out["builtin_max_age"] and math.isfinite(out["costly_age"])
    assert len(_csv(no_out() / "python_scheduler.csv")) == 3


def test_authors_vs_paper(no_out: Callable[[], Path]) -> None:
    rows = _load("authors_vs_paper").main(["--runs", "2", "--horizon", "40"])
    assert [r["setting"] for r in rows] == ["paper", "authors"]
    stored = _csv(no_out() / "authors_vs_paper.csv")
    for r, s in zip(rows, stored, strict=True):
        assert math.isclose(float(s["full_over_v1"]), r["Full_total"] / r["V1_total"])


def test_from_python_control(no_out: Callable[[], Path]) -> None:
    """The motors tailwncs samples are control.c2d's; both plants simulate every method without
    diverging; the fleet file written holds the continuous models and reads back."""
    out = _load("from_python_control").main(["--systems", "3", "--runs", "2", "--horizon", "40"])
    assert out["c2d_gap"] <= 1e-12
    assert out["csv"] == no_out() / "from_python_control.csv"
    stored = _csv(out["csv"])
    assert [(r["plant"], r["method"]) for r in stored] == [(r["plant"], r["method"]) for r in out["rows"]]
    assert {r["plant"] for r in stored} == {"dc_motors", "quadrotor"} and len(stored) == 6
    for r in stored:
        assert int(r["diverged_runs"]) == 0 and math.isfinite(float(r["total_cost"])) and float(r["dt"]) == 0.01
    fleet = tailwncs.Scenario.from_toml(out["toml"])
    assert fleet.num_systems == 3 and fleet.dt == 0.01 and all(s.Ac is not None for s in fleet.systems)
    assert len({json.dumps(s.Ac) for s in fleet.systems}) == 3  # three inertias


# --- python -m tailwncs, --version --------------------------------------------------------------


def _module(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tailwncs", *args], capture_output=True, text=True, timeout=120)


def test_python_m_tailwncs_version() -> None:
    r = _module("--version")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"tailwncs {tailwncs.__version__}"


def test_python_m_tailwncs_help_lists_every_command() -> None:
    r = _module("--help")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: tailwncs")
    for cmd in ("simulate", "train", "reproduce", "ablate", "leaderboard", "sweep", "fit-gpr", "--version"):
        assert cmd in r.stdout


def test_python_m_tailwncs_runs_a_command_and_reports_errors() -> None:
    ok = _module("simulate", "--no-progress", "--systems", "2", "--runs", "2", "--horizon", "20")
    assert ok.returncode == 0, ok.stderr
    assert "total_cost" in ok.stdout
    bad = _module("simulate", "--no-progress", "--method", "nope", "--runs", "2", "--horizon", "20")
    assert bad.returncode == 2 and "error:" in bad.stderr


def test_cli_version_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"tailwncs {tailwncs.__version__}"


# --- the documentation build -------------------------------------------------------------------


def test_ci_installs_the_docs_extra() -> None:
    """.ci/run installs the documentation tools by name (not the package again): the same list as
    the `docs` extra of pyproject.toml, then builds with warnings as errors."""
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["docs"]
    ci = (ROOT / ".ci" / "run").read_text()
    # Each command may run through .ci/run's timer: `step "name" command...`.
    line = next(x for x in ci.splitlines() if re.match(r'(step "[^"]*" )?python -m pip install .*mkdocs', x))
    words = shlex.split(line)
    words = words[2:] if words[0] == "step" else words
    assert sorted(words[4:]) == sorted(extra)
    assert re.search(r'^(\S+=\S+ )*(step "[^"]*" )?mkdocs build --strict$', ci, flags=re.MULTILINE)
