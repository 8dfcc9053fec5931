"""``tailwncs sweep``: the sweep file, cells and chunks, bit-identical rows whatever the executor or
the chunking, resumption after a kill, and input errors."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import tailwncs
from tailwncs import InvalidInputError
from tailwncs.experiments.sweep import SweepSpec, load, summarize, sweep

# The minimal form, with small runs and horizon so the test is fast.
MINIMAL = """
base = "paper"              # or "authors"; a [scenario] table overrides fields
methods = ["V1", "Full"]
runs = 4
horizon = 60
seed = 0
chunk_runs = 2
[system]
plant = "mountain_car"
[axes]                      # grid over every combination
num_systems = [2, 3]
v = [1.0, 10.0, 100.0]
"""


@pytest.fixture
def sweep_file(tmp_path: Path) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(MINIMAL)
    return p


def _rows(table) -> list[tuple]:  # noqa: ANN001
    d = table.to_pydict()
    keys = sorted(d)
    return sorted(zip(*(d[k] for k in keys), strict=True)), keys


def test_minimal_sweep_file(sweep_file: Path, tmp_path: Path) -> None:
    table = tailwncs.sweep(sweep_file, tmp_path / "out")
    assert table.num_rows == 2 * 3 * 2 * 4  # cells x methods x runs
    for col in (
        "method",
        "num_systems",
        "v",
        "run",
        "total_cost",
        "comm_cost",
        "stability_cost",
        "control_cost",
        "aoi",
        "power",
        "diverged_slot",
        "scenario_hash",
        "fairness",
        "ca_differs",
    ):
        assert col in table.column_names, col
    rows = summarize(table)
    assert len(rows) == 12 and all(r["runs"] == 4 for r in rows)
    # a cell's rows equal a direct simulate call with the same seed
    d = table.to_pydict()
    # (the paper setting: the mountain car and its policies tail_mc / classic_mc)
    sc = tailwncs.Scenario.paper(
        3, system={"plant": "mountain_car"}, v=10.0, tail_policy="tail_mc", classic_policy="classic_mc"
    )
    direct = tailwncs.simulate(sc, "Full", runs=4, horizon=60, seed=0).total_cost
    mine = [
        d["total_cost"][i]
        for i in range(table.num_rows)
        if d["num_systems"][i] == 3 and d["v"][i] == 10.0 and d["method"][i] == "Full"
    ]
    assert sorted(mine) == sorted(direct.tolist())


def test_chunking_and_zip_do_not_change_rows(tmp_path: Path) -> None:
    base = dict(
        base="paper",
        methods=["V1", "Full"],
        runs=5,
        horizon=40,
        seed=3,
        system={"plant": "mountain_car"},
        axes={"num_systems": [2]},
        zip={"psi_beta": [1.0, 2.0], "psi_p": [1.0, 0.5]},
    )
    a = sweep({**base, "chunk_runs": 5}, tmp_path / "a")
    b = sweep({**base, "chunk_runs": 2}, tmp_path / "b")
    assert _rows(a) == _rows(b)
    assert sorted(set(a.to_pydict()["psi_beta"])) == [1.0, 2.0]


def test_ray_executor_matches_local(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    spec = dict(
        base="paper",
        methods=["V1", "Full"],
        runs=4,
        horizon=40,
        seed=1,
        chunk_runs=2,
        system={"plant": "mountain_car"},
        axes={"num_systems": [2, 3]},
    )
    local = sweep(spec, tmp_path / "local")
    ray_t = sweep(spec, tmp_path / "ray", executor="ray")
    assert _rows(local) == _rows(ray_t)


def test_killed_sweep_resumes_without_loss_or_duplicates(sweep_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    # The child process dies abruptly (os._exit) right after its third chunk is stored.
    code = textwrap.dedent(
        f"""
        import os
        from tailwncs.experiments.sweep import sweep
        n = []
        def hook(chunk):
            n.append(chunk)
            if len(n) == 3:
                os._exit(9)
        sweep({str(sweep_file)!r}, {str(out)!r}, on_chunk=hook)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 9, proc.stderr
    parts = list(out.glob("part-*.parquet"))
    assert len(parts) == 3 and not list(out.glob("*.tmp"))
    resumed = sweep(sweep_file, out)
    full = sweep(sweep_file, tmp_path / "uninterrupted")
    assert _rows(resumed) == _rows(full)
    assert resumed.num_rows == full.num_rows == 48
    # every stored part is a whole chunk
    assert all(pq.read_table(p).num_rows == 2 for p in out.glob("part-*.parquet"))
    assert load(out).num_rows == 48


def test_bad_sweep_files(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError, match="axes.warp"):
        SweepSpec.from_dict({"axes": {"warp": [1]}})
    with pytest.raises(InvalidInputError, match="zip"):
        SweepSpec.from_dict({"zip": {"psi_beta": [1.0], "psi_p": [1.0, 2.0]}})
    with pytest.raises(InvalidInputError, match="unknown keys"):
        SweepSpec.from_dict({"run": 3})
    with pytest.raises(InvalidInputError, match="method"):
        SweepSpec.from_dict({"methods": ["V9"]})
    with pytest.raises(InvalidInputError, match="v"):
        SweepSpec.from_dict({"axes": {"v": [-1.0]}})
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe not toml")
    with pytest.raises(InvalidInputError, match="bad.toml"):
        SweepSpec.from_toml(bad)
    with pytest.raises(InvalidInputError, match="executor"):
        sweep({"runs": 1, "horizon": 5}, tmp_path / "x", executor="slurm")


def _sorted_records(rows: list[dict]) -> list[tuple]:
    keys = sorted(rows[0])
    return sorted(tuple(r[k] for k in keys) for r in rows)


def test_store_is_a_parquet_dataset(sweep_file: Path, tmp_path: Path) -> None:
    """pandas, pyarrow.dataset and DuckDB read the folder as is, with the rows sweep() returns."""
    import duckdb
    import pandas as pd
    import pyarrow.dataset as ds

    out = tmp_path / "store"
    table = sweep(sweep_file, out, progress=False)
    assert (out / "_sweep.json").exists() and not (out / "sweep.json").exists()
    want = _sorted_records(table.to_pylist())
    assert _sorted_records(pd.read_parquet(out).to_dict("records")) == want
    assert _sorted_records(pq.read_table(out).to_pylist()) == want
    assert _sorted_records(ds.dataset(out).to_table().to_pylist()) == want
    con = duckdb.connect()
    cur = con.execute(f"SELECT * FROM read_parquet('{out}/*.parquet')")
    names = [d[0] for d in cur.description]
    assert _sorted_records([dict(zip(names, r, strict=True)) for r in cur.fetchall()]) == want


def test_mixed_int_and_float_axis_has_one_type(tmp_path: Path) -> None:
    import pyarrow.dataset as ds

    spec = dict(runs=2, horizon=20, chunk_runs=2, methods=["V1"], axes={"num_systems": [2], "v": [1, 2.5]})
    out = tmp_path / "mixed"
    table = sweep(spec, out, progress=False)
    assert ds.dataset(out).to_table().num_rows == table.num_rows == 4
    assert str(ds.dataset(out).schema.field("v").type) == "double"


def test_store_sets_another_sweeps_parts_aside(tmp_path: Path) -> None:
    """A sweep with other inputs moves the old parts to _superseded/ (readers skip it, nothing is
    lost); going back reuses them without simulating again; extending a sweep keeps its parts."""
    spec = dict(runs=2, horizon=20, chunk_runs=1, methods=["V1"], axes={"num_systems": [2]})
    out = tmp_path / "one"
    first = sweep(spec, out, progress=False)
    grown = sweep({**spec, "runs": 3, "methods": ["V1", "V4"]}, out, progress=False)  # extends
    assert grown.num_rows == 6 and len(list(out.glob("part-*.parquet"))) == 6
    other = sweep({**spec, "horizon": 25}, out, progress=False)
    assert other.num_rows == 2 and pq.read_table(out).num_rows == 2  # the dataset is this sweep
    assert len(list((out / "_superseded").glob("part-*.parquet"))) == 6
    kept = {p.name: p.stat().st_mtime_ns for p in (out / "_superseded").glob("part-*.parquet")}
    back = sweep(spec, out, progress=False, on_chunk=lambda c: pytest.fail(f"{c} simulated again"))
    assert _rows(back) == _rows(first)
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("part-*.parquet")} == {
        n: t for n, t in kept.items() if n in {p.name for p in out.glob("part-*.parquet")}
    }
    assert pq.read_table(out).num_rows == 2


def test_legacy_manifest_is_moved_out_of_the_readers_way(tmp_path: Path) -> None:
    spec = dict(runs=1, horizon=10, chunk_runs=1, methods=["V1"], axes={"num_systems": [2]})
    out = tmp_path / "old"
    out.mkdir()
    (out / "sweep.json").write_text("{}")
    sweep(spec, out, progress=False)
    assert not (out / "sweep.json").exists()
    assert pq.read_table(out).num_rows == 1


def test_two_sweeps_on_one_store(sweep_file: Path, tmp_path: Path) -> None:
    """While a sweep writes a store, a second one on it stops with StoreBusyError; the first one's
    rows are complete and not duplicated, and the lock goes with the process that held it."""
    from tailwncs.errors import StoreBusyError

    out = tmp_path / "busy"
    marker = tmp_path / "first-chunk-done"
    code = textwrap.dedent(
        f"""
        import pathlib, time
        from tailwncs.experiments.sweep import sweep
        def hook(chunk):
            pathlib.Path({str(marker)!r}).touch()
            time.sleep(0.5)
        sweep({str(sweep_file)!r}, {str(out)!r}, progress=False, on_chunk=hook)
        """
    )
    first = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not marker.exists():
            assert first.poll() is None, first.stderr.read() if first.stderr else ""
            assert time.monotonic() < deadline
            time.sleep(0.05)
        with pytest.raises(StoreBusyError, match="another sweep"):
            sweep(sweep_file, out, progress=False)
    finally:
        assert first.wait(timeout=300) == 0
    again = sweep(sweep_file, out, progress=False)  # the lock was released with the process
    full = sweep(sweep_file, tmp_path / "alone", progress=False)
    assert _rows(again) == _rows(full) and again.num_rows == 48


def test_plot_command_draws_a_sweep(sweep_file: Path, tmp_path: Path) -> None:
    """`tailwncs plot DIR --x AXIS --y METRIC --hue COLUMN --log --out FILE` writes the figure; its
    numbers are summarize()'s means; bad names are one `error:` line naming the option."""
    from tailwncs.cli import main
    from tailwncs.experiments.plot import group_stats

    out = tmp_path / "store"
    table = sweep(sweep_file, out, progress=False)
    png = tmp_path / "fig.png"
    assert main(["plot", str(out), "--x", "num_systems", "--y", "total_cost", "--log", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # pooled over v: the mean per (method, M) over all of that M's runs
    stats = group_stats(table, "num_systems", "total_cost", "method")
    d = table.to_pydict()
    for method, rows in stats.items():
        for m, mean, _, n in rows:
            vals = [
                d["total_cost"][i]
                for i in range(table.num_rows)
                if d["method"][i] == method and d["num_systems"][i] == m and d["diverged_slot"][i] < 0
            ]
            assert n == len(vals) and abs(mean - sum(vals) / n) <= 1e-12 * max(1.0, abs(mean))
    assert main(["plot", str(out), "--x", "v", "--y", "aoi", "--hue", "num_systems"]) == 0
    assert (tmp_path / "store-aoi-vs-v.png").exists()
    assert pq.read_table(out).num_rows == table.num_rows  # the store is still a clean dataset


def test_plot_command_errors(sweep_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tailwncs.cli import main

    out = tmp_path / "store"
    sweep(sweep_file, out, progress=False)
    assert main(["plot", str(out), "--x", "warp", "--y", "total_cost"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: invalid `x`") and "num_systems" in err and err.count("\n") == 1
    assert main(["plot", str(out), "--x", "v", "--y", "speed"]) == 2
    assert "invalid `y`" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "nowhere"), "--x", "v", "--y", "aoi"]) == 2
    assert "invalid `store`" in capsys.readouterr().err
