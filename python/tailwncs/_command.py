"""The command line a trained policy records in its metadata, without the training machine's paths.

A policy file records the command that trained it, so that anyone can retrain it
(``tailwncs reproduce --retrain`` reruns it). The paths of the machine it ran on say nothing
elsewhere and would ship with the package data, so they are replaced by placeholders: the output
directory is always ``DIR`` (``--out DIR``), and any other absolute path keeps its file name under
``PATH`` (``--config /home/me/fleet.toml`` is recorded as ``--config PATH/fleet.toml``). Relative
paths stay as they are: they name the same file from the directory the command is run in.
"""

from __future__ import annotations

import os
import shlex
from collections.abc import Sequence
from pathlib import PurePosixPath, PureWindowsPath

#: Placeholder of the output directory (the value of ``--out``).
OUT_PLACEHOLDER = "DIR"
#: Placeholder of the directory of any other absolute path.
PATH_PLACEHOLDER = "PATH"


def _is_machine_path(text: str) -> bool:
    """Whether ``text`` is an absolute path of some machine: POSIX (``/...``), home-relative
    (``~...``), or Windows (``C:\\...``, ``C:/...``, ``\\\\server\\share``), whatever the OS
    this runs on."""
    return text.startswith(("/", "~")) or PureWindowsPath(text).is_absolute() or os.path.isabs(text)


def _placeholder(path: str) -> str:
    """``PATH/<file name>`` for an absolute path (``PATH`` alone for a root or a bare drive)."""
    name = PureWindowsPath(path).name if "\\" in path else PurePosixPath(path).name
    return f"{PATH_PLACEHOLDER}/{name}" if name else PATH_PLACEHOLDER


def portable_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` with ``--out``'s value (``--out X`` or ``--out=X``) as ``DIR`` and every other
    absolute path (an argument, or an ``--option=value``'s value) as ``PATH/<file name>``."""
    out: list[str] = []
    after_out = False
    for arg in argv:
        if after_out:
            out.append(OUT_PLACEHOLDER)
            after_out = False
        elif arg == "--out":
            out.append(arg)
            after_out = True
        elif arg.startswith("--out="):
            out.append(f"--out={OUT_PLACEHOLDER}")
        elif arg.startswith("--") and "=" in arg:
            option, value = arg.split("=", 1)
            out.append(f"{option}={_placeholder(value)}" if _is_machine_path(value) else arg)
        else:
            out.append(_placeholder(arg) if _is_machine_path(arg) else arg)
    return out


def portable_command(argv: Sequence[str], prog: str = "tailwncs") -> str:
    """The shell command ``prog argv...`` (quoted as the shell reads it back) with the paths of
    :func:`portable_argv` replaced by placeholders."""
    return shlex.join([prog, *portable_argv(argv)])
