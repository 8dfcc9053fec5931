"""The ``tailwncs`` command: simulate, reproduce (with resume), fit-gpr, error reporting, the entry
point, and that neither simulating nor reproducing imports torch."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

import tailwncs
from tailwncs import Method, Scenario
from tailwncs.cli import build_parser, main
from tailwncs.sim import METRICS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SIM = ["simulate", "--no-progress"]
POLICY_DIR = Path(tailwncs.__file__).parent / "data" / "policies"


def _entry_point() -> list[str]:
    exe = Path(sys.executable).with_name("tailwncs")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "tailwncs.cli"]


# --- simulate --------------------------------------------------------------------------------------


def test_simulate_prints_every_metric(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main([*SIM, "--method", "Full", "--systems", "3", "--runs", "4", "--horizon", "50"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "Full" in out and "M=3" in out and "runs=4" in out and "K=50" in out
    s = tailwncs.simulate(Scenario.paper(3), "Full", runs=4, horizon=50, seed=0).summary()
    for m in METRICS:
        assert m in out
        assert f"{s[m]:.6g}" in out, m  # the table shows the API's summary


def test_simulate_progress_bar_gives_the_same_result(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "--method", "V2", "--systems", "2", "--runs", "8", "--horizon", "30"]
    assert main(args) == 0
    with_bar = capsys.readouterr().out
    assert main([*args, "--no-progress"]) == 0
    without = capsys.readouterr().out
    s = tailwncs.simulate(Scenario.paper(2), "V2", runs=8, horizon=30).summary()
    assert f"{s['total_cost']:.6g}" in with_bar and f"{s['total_cost']:.6g}" in without


def test_simulate_out_parquet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.parquet"
    assert main([*SIM, "--method", "V1", "--systems", "3", "--runs", "4", "--horizon", "50", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    table = pq.read_table(out)
    assert table.num_rows == 4 * 3
    assert {"run", "system", "stability_cost", "control_cost", "comm_cost", "aoi", "power"} <= set(table.column_names)
    assert set(table.column("method").to_pylist()) == {"V1"}
    # The file records the command that wrote it and gives back the scenario it ran.
    command = table.schema.metadata[b"command"].decode()
    assert command == f"tailwncs simulate --no-progress --method V1 --systems 3 --runs 4 --horizon 50 --out {out}"
    assert tailwncs.load_result(out)[1] == Scenario.paper(3)


def test_simulate_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "scenario.toml"
    cfg.write_text("num_systems = 2\nv = 50.0\ngamma0_db = 15.0\n\n[system]\nnoise_var = 0.05\n")
    scenario = Scenario.from_toml(cfg)
    assert main([*SIM, "--config", str(cfg), "--runs", "3", "--horizon", "40", "--method", "V4"]) == 0
    out = capsys.readouterr().out
    assert "M=2" in out
    s = tailwncs.simulate(scenario, "V4", runs=3, horizon=40).summary()
    assert all(f"{s[m]:.6g}" in out for m in METRICS)
    paper = tailwncs.simulate(Scenario.paper(2), "V4", runs=3, horizon=40).summary()
    assert f"{paper['total_cost']:.6g}" not in out  # the file's scenario, not the paper's

    # --systems resizes the file's fleet, keeping its other settings
    assert main([*SIM, "--config", str(cfg), "--systems", "4", "--runs", "3", "--horizon", "40"]) == 0
    out = capsys.readouterr().out
    assert "M=4" in out
    s = tailwncs.simulate(Scenario.paper(4, v=50.0, gamma0_db=15.0, system={"noise_var": 0.05}), "Full", 3, 40)
    assert f"{s.summary()['total_cost']:.6g}" in out

    # a full [[systems]] file written by Scenario.to_toml
    full = tmp_path / "full.toml"
    Scenario.paper(3, zeta=0.2).to_toml(full)
    assert main([*SIM, "--config", str(full), "--runs", "2", "--horizon", "20"]) == 0
    assert "M=3" in capsys.readouterr().out


def test_simulate_plant(capsys: pytest.CaptureFixture[str]) -> None:
    """Without --config, simulate runs Scenario.paper: the mountain car, or --plant's plant."""
    assert main([*SIM, "--plant", "linear", "--method", "V1", "--systems", "2", "--runs", "2", "--horizon", "20"]) == 0
    out = capsys.readouterr().out
    s = tailwncs.simulate(Scenario.paper(2, plant="linear"), "V1", runs=2, horizon=20).summary()
    assert "(2 x linear)" in out and "policy=tail " in out and f"{s['total_cost']:.6g}" in out
    assert main([*SIM, "--plant", "linear", "--config", "x.toml", "--runs", "2", "--horizon", "20"]) == 2
    assert capsys.readouterr().err.startswith("error: invalid `--plant`")


def test_simulate_components(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--scheduler", "max_age", "--predictor", "kalman", "--policy", "lqr"]
    assert main([*SIM, *args, "--systems", "3", "--runs", "3", "--horizon", "40"]) == 0
    out = capsys.readouterr().out
    assert "max_age+kalman+lqr" in out
    s = tailwncs.simulate(Scenario.paper(3), Method("max_age", "kalman", "lqr"), runs=3, horizon=40).summary()
    assert all(f"{s[m]:.6g}" in out for m in METRICS)
    # a partial override keeps the rest of --method
    assert (
        main([*SIM, "--method", "V2", "--predictor", "kalman", "--systems", "2", "--runs", "2", "--horizon", "20"]) == 0
    )
    assert "round_robin+kalman+tail" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["--systems", "0"], "num_systems"),
        (["--systems", "-2"], "num_systems"),
        (["--method", "V9"], "method"),
        (["--method", "V9", "--scheduler", "max_age"], "method"),
        (["--horizon", "0"], "horizon"),
        (["--runs", "0"], "runs"),
        (["--seed", "-1"], "seed"),
        (["--policy", "ddpg"], "policy"),
        (["--policy", "missing/policy.json"], "policy"),
        (["--config", "does/not/exist.toml"], "config"),
    ],
    ids=lambda v: " ".join(v) if isinstance(v, list) else v,
)
def test_simulate_bad_input(args: list[str], name: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main([*SIM, "--runs", "2", "--horizon", "10", *args])
    cap = capsys.readouterr()
    assert rc == 2
    assert cap.out == ""
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith(f"error: invalid `{name}"), cap.err
    assert "Traceback" not in cap.err


def test_simulate_bad_config_value(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("num_systems = 2\n[system]\nQ = [[1.0, 0.0], [0.0, -1.0]]\n")
    assert main([*SIM, "--config", str(cfg), "--runs", "2", "--horizon", "10"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: invalid") and "`Q`" in err and len(err.strip().splitlines()) == 1


def test_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for args in (["simulate", "--scheduler", "fifo"], ["simulate", "--systems", "three"], ["bogus"], []):
        with pytest.raises(SystemExit) as info:
            main(args)
        assert info.value.code == 2
        assert "Traceback" not in capsys.readouterr().err


def _sub_parsers(parser: argparse.ArgumentParser, prefix: str = "tailwncs") -> dict[str, argparse.ArgumentParser]:
    """The parser and every sub-command's parser, at any depth, by their command."""
    out = {prefix: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_sub_parsers(sub, f"{prefix} {name}"))
    return out


def test_every_option_of_every_command_has_help() -> None:
    parsers = _sub_parsers(build_parser())
    assert {"tailwncs simulate", "tailwncs train", "tailwncs methods", "tailwncs policies"} <= set(parsers)
    missing = [
        f"{command} {action.option_strings[0] if action.option_strings else action.dest}"
        for command, parser in parsers.items()
        for action in parser._actions
        if not isinstance(action, argparse._SubParsersAction)
        and (action.help is None or action.help == argparse.SUPPRESS or not action.help.strip())
    ]
    assert missing == []
    # The sub-commands themselves are described in `tailwncs --help`.
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert all(c.help and c.help.strip() for c in sub._choices_actions)
    assert [c.dest for c in sub._choices_actions] == list(sub.choices)


def test_methods_lists_every_preset_with_its_components(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["methods"]) == 0
    lines = capsys.readouterr().out.splitlines()
    # The policy each role runs per setting: the shipped one trained on the setting's plant.
    runs = {
        "tail": ("tail_mc", "tail", "authors_tail"),
        "classic": ("classic_mc", "classic", "authors_classic"),
        "aware": ("tail_age", "none trained on linear", "tail_age"),
    }
    runs["gated"] = runs["tail"]  # the settings' default M is a light load (M <= 5 C)
    assert [line.split()[0] for line in lines[1 : 1 + len(tailwncs.METHODS)]] == list(tailwncs.METHODS)
    for line, (name, m) in zip(lines[1:], tailwncs.METHODS.items(), strict=False):
        cells = [c for c in line.split("  ") if c.strip()]
        assert [c.strip() for c in cells] == [name, m.scheduler_kind, m.predictor, m.policy, *runs[m.policy]], name


def test_policies_lists_every_shipped_file_with_its_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["policies"]) == 0
    out = capsys.readouterr().out
    names = [line for line in out.splitlines() if line and not line.startswith(" ")]
    shipped = sorted(p.stem for p in POLICY_DIR.glob("*.json"))
    assert names == [*shipped, "lqr", "zero"]
    text = out.splitlines()
    for stem in shipped:
        data = json.loads((POLICY_DIR / f"{stem}.json").read_text())
        meta = data["meta"]
        at = text.index(stem)
        # Each block: the name, then one "  field  value" line per column (the value whole).
        fields = {line[:25].strip(): line[25:] for line in text[at + 1 : at + 7]}
        assert fields["kind"].startswith(data["kind"])
        for key in ("plant", "observation", "predictor"):
            assert fields[key] == meta[key], (stem, key)
        age = meta["family"] if data["kind"] == "scorer" else meta["age_process"]
        assert fields["age process or family"] == age, stem
        assert fields["command"] == meta.get("command", f"none (source: {meta.get('source')})"), stem


def test_entry_point() -> None:
    cmd = _entry_point()
    ok = subprocess.run(
        [*cmd, *SIM, "--method", "V1", "--systems", "2", "--runs", "2", "--horizon", "20"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0, ok.stderr
    assert all(m in ok.stdout for m in METRICS)
    bad = subprocess.run([*cmd, *SIM, "--horizon", "0"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip().startswith("error: invalid `horizon`") and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_no_torch_import() -> None:
    code = (
        "import sys, tailwncs; from tailwncs.experiments import reproduce; import tailwncs.cli; "
        "tailwncs.simulate(tailwncs.Scenario.paper(3), 'Full', runs=1, horizon=20); "
        "assert 'torch' not in sys.modules, 'torch imported'; "
        "assert 'stable_baselines3' not in sys.modules, 'stable_baselines3 imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


# --- reproduce -------------------------------------------------------------------------------------


ABLATE = ["ablate", "--runs", "2", "--horizon", "20"]


@pytest.fixture(scope="module")
def ablated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ablate") / "local"
    assert main([*ABLATE, "--out", str(out)]) == 0
    return out


def test_ablate_cli(ablated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (ablated / "ablation.csv").exists() and (ablated / "fig_ablation.png").exists()
    assert "decide" in (ablated / "report.md").read_text()
    assert main(["ablate", "--runs", "1", "--out", str(ablated)]) == 2
    assert "--runs" in capsys.readouterr().err


# --- fit-gpr ---------------------------------------------------------------------------------------


def test_fit_gpr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "gpr.toml"
    assert main(["fit-gpr", "--out", str(out)]) == 0
    rec = tomllib.loads(out.read_text())
    for key in ("h", "l", "s", "noise"):
        assert isinstance(rec[key], float) and math.isfinite(rec[key]) and rec[key] > 0, key
    assert "h =" in capsys.readouterr().out
    Scenario.paper(2, gpr_h=rec["h"], gpr_l=rec["l"], gpr_s=rec["s"], gpr_noise=rec["noise"])  # usable as-is


def test_ablate_on_ray_matches_local(ablated: Path, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    assert main([*ABLATE, "--executor", "ray", "--out", str(tmp_path / "ray")]) == 0
    assert (ablated / "ablation.csv").read_text() == (tmp_path / "ray" / "ablation.csv").read_text()


def test_train_scheduler_writes_weights_curve_and_meta(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    args = ["train-scheduler", "--steps", "512", "--n-envs", "2", "--num-systems", "3,4", "--horizon", "16"]
    assert main([*args, "--out", str(tmp_path), "--no-progress"]) == 0
    names = ["scheduler.json", "scheduler_curve.png", "scheduler_ppo.zip", "scheduler_returns.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names  # the metadata lives in the .json alone
    assert (tmp_path / "scheduler_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    meta = json.loads((tmp_path / "scheduler.json").read_text())["meta"]
    command = meta["command"]
    assert command.startswith("tailwncs train-scheduler --steps 512") and "--out DIR" in command
    # What `tailwncs policies` lists of a scheduler: its plant, observation, predictor and family.
    assert meta["plant"] == Scenario.paper(3).systems[0].plant and meta["predictor"] == "kalman"
    assert meta["family"] == "M in [3, 4], dealt to the 2 environments in turn" and "AoI" in meta["observation"]
    assert str(tmp_path) not in command and "/" not in command  # no path of this machine
    # The weights run in the core as scheduler kind `learned`.
    assert main(["simulate", "--scheduler", "learned", "--systems", "3", "--runs", "2", "--horizon", "20",
                 "--no-progress"]) == 0  # fmt: skip
    meth = {"scheduler": {"kind": "learned", "path": str(tmp_path / "scheduler.json")}, "predictor": "kalman",
            "policy": "aware"}  # fmt: skip
    res = tailwncs.simulate(tailwncs.Scenario.paper(3), meth, runs=2, horizon=20)
    assert res.runs == 2


def test_train_scheduler_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train-scheduler", "--num-systems", "0,3"]) == 2
    assert "--num-systems" in capsys.readouterr().err
    assert main(["train-scheduler", "--hidden", "x"]) == 2
    assert "--hidden" in capsys.readouterr().err
