"""What ships in ``python/tailwncs/data`` holds no path of the machine that produced it, and each
shipped policy has one metadata source: the ``meta`` inside its ``.json`` (docs/design.md,
"Package data").

The checks are functions of the data directory, so they can be pointed at any copy of it; the
tests run them on the package's own. Detection reads every file that is UTF-8 text (whatever its
suffix), the raw text and, for JSON, every decoded key and string as well (so an escaped
``C:\\\\Users`` or ``\\/home`` is seen as the path it is)."""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "python" / "tailwncs" / "data"

#: The suffixes package data is written in; every file with one must be UTF-8 text.
TEXT_SUFFIXES = {".json", ".csv", ".toml", ".txt"}

#: An absolute path of some machine:
#: - POSIX: a ``/`` starting a token (at the start, or after whitespace, a quote, ``=``, ``(``,
#:   ``[``, ``{``, ``,``, ``;``, ``:``, ``|``, ``>`` or ``@``) and followed by a file-name character;
#:   ``//`` is excluded, so ``https://host/path`` (whose slashes follow ``:`` and ``/``) is not
#:   flagged, and neither are relative paths (``DIR/tail.json``, ``tools/run.py``: the slash
#:   follows a name) nor a spaced-out division (``a / b``);
#: - home-relative: ``~/`` (or ``~user/``) starting a token;
#: - Windows: a drive letter standing alone, then ``:\`` or ``:/`` (``C:\Users``, ``D:/x``);
#:   ``https://`` is not one, its ``s`` follows a letter;
#: - UNC: ``\\server``;
#: - ``file:`` URLs, the one kind of URL that names a local path.
MACHINE_PATH = re.compile(
    r"""(?:^|(?<=[\s"'`=(\[{,;:|>@]))/(?!/)[A-Za-z0-9._~$-]"""
    r"""|(?:^|(?<=[\s"'`=(\[{,;:|>@]))~[A-Za-z0-9._-]*/"""
    r"""|(?<![A-Za-z0-9])[A-Za-z]:[\\/]"""
    r"""|(?<![\\\w])\\\\[A-Za-z0-9.$_-]"""
    r"""|\bfile:/""",
    re.MULTILINE,
)


def text_files(root: Path) -> Iterator[tuple[Path, str]]:
    """Every file under ``root`` that is UTF-8 text, with its text."""
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        try:
            yield path, path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            assert path.suffix not in TEXT_SUFFIXES, f"{path} is not UTF-8 text"


def _json_strings(value: object) -> Iterator[str]:
    """Every key and string of a decoded JSON value."""
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield str(k)
            yield from _json_strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _json_strings(v)


def machine_paths(root: Path) -> list[str]:
    """``file: match in context`` for every machine path in the text files under ``root``."""
    found = []
    for path, text in text_files(root):
        texts = [text]
        if path.suffix == ".json":
            texts += _json_strings(json.loads(text))
        for t in texts:
            for m in MACHINE_PATH.finditer(t):
                token = re.match(r"""[^\s"',;)\]}]*""", t[m.start() :]).group()
                context = t[max(m.start() - 30, 0) : m.start() + len(token) + 10].replace("\n", " ")
                found.append(f"{path.relative_to(root)}: {token!r} in ...{context}...")
    return found


def metadata_sources(root: Path) -> list[str]:
    """What breaks "one metadata source per policy" in ``root/policies``: a policy ``X.json``
    without a non-empty ``meta`` object, a ``tailwncs`` command whose ``--out`` is not ``DIR``,
    or any file besides the policies and their ``X_returns.csv`` training logs (a ``X_meta.json``
    or ``X_command.txt`` copy, which would drift from the ``meta`` it repeats)."""
    policies = root / "policies"
    problems = []
    names = {p.stem for p in policies.glob("*.json")}
    for path in sorted(policies.iterdir()):
        if path.suffix == ".json" and not path.stem.endswith("_meta"):
            meta = json.loads(path.read_text()).get("meta")
            if not isinstance(meta, dict) or not meta:
                problems.append(f"{path.name}: no `meta` object")
                continue
            command = meta.get("command")
            if isinstance(command, str) and command.startswith("tailwncs "):
                argv = shlex.split(command)
                outs = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--out"]
                outs += [a.split("=", 1)[1] for a in argv if a.startswith("--out=")]
                if any(o != "DIR" for o in outs):
                    problems.append(f"{path.name}: command's --out is {outs}, expected DIR")
        elif not (path.name.endswith("_returns.csv") and path.name[: -len("_returns.csv")] in names):
            problems.append(f"{path.name}: not a policy or its returns log (the metadata belongs in the .json)")
    return problems


def test_package_data_holds_no_machine_path() -> None:
    assert DATA.is_dir(), DATA
    assert machine_paths(DATA) == []


def test_every_policy_keeps_its_metadata_in_its_json() -> None:
    assert sorted(p.name for p in (DATA / "policies").glob("*.json"))  # the check saw policies
    assert metadata_sources(DATA) == []


@pytest.mark.parametrize(
    "text",
    [
        "--out /root/x",
        "--out /home/me/out",
        '"command": "tailwncs train --out /tmp/stale_pol"',
        "--out=/work/train_out",
        "cd /Users/me && run",
        "C:\\Users\\me\\policies",
        "D:/data/x.json",
        "\\\\server\\share\\p",
        "~/runs/out",
        "(out='/opt/x')",
        "x,/srv/y,z",
        "file:///home/me/x",
    ],
)
def test_detection_flags_machine_paths(text: str) -> None:
    assert MACHINE_PATH.search(text), text


@pytest.mark.parametrize(
    "text",
    [
        "https://github.com/rasikavijithasena/TailBasedControl",
        "http://example.org/a/b",
        "--out DIR --agent AGENTS/tail.msh --src SCRIPTS",
        "python tools/authors_scripts/run.py RR.py --out results.jsonl",
        "out='build/enac'  # then build/enac/classic.json -> authors_classic.json",
        "log(total cost / V1's)",
        "x0 ~ U(-3, 3)^2, diag(|W_sigma x| + 1e-6)^2",
        "PATH/fleet.toml",
    ],
)
def test_detection_leaves_urls_and_relative_paths(text: str) -> None:
    assert not MACHINE_PATH.search(text), text


def test_recorded_training_commands_use_placeholders() -> None:
    """What ``tailwncs train`` and ``train-scheduler`` record (``tailwncs._command``) passes the
    check above, whatever paths the user gave."""
    from tailwncs._command import portable_argv, portable_command

    argv = ["train", "--out", "/home/me/runs", "--config", "/home/me/fleet.toml", "--seed", "0"]
    assert portable_command(argv) == "tailwncs train --out DIR --config PATH/fleet.toml --seed 0"
    assert portable_argv(["--out=C:\\runs", "--config=C:\\x\\f.toml", "--config", "rel/f.toml"]) == [
        "--out=DIR",
        "--config=PATH/f.toml",
        "--config",
        "rel/f.toml",
    ]
    assert portable_argv(["--out", "relative/dir"]) == ["--out", "DIR"]
    assert not MACHINE_PATH.search(portable_command(argv))


def test_no_tracked_file_points_outside_the_repository() -> None:
    """No tracked text file names the design notes kept outside the repository, nor this
    checkout's or this user's absolute path (the checks above cover package data by pattern;
    this one covers the docs, the code, the tools and the examples too)."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True, check=True).stdout.split()
    outside = ["DESIGN" + ".md", "STYLE" + ".md", str(root) + "/"]
    if len(Path.home().parts) > 1:  # a home of "/" would match every URL
        outside.append(str(Path.home()) + "/")
    found = []
    for name in files:
        path = root / name
        # This file holds machine paths on purpose: the detector's examples above.
        if name == "tests/test_package_data.py" or path.suffix in {".png", ".so", ".parquet"} or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        found += [f"{name}: {s}" for s in outside if s in text]
    assert found == []
