"""Checks of command-line arguments shared by the commands (``tailwncs.cli``, the train command of
``tailwncs.train_command``): each raises an error of the ``tailwncs`` hierarchy naming the option."""

from __future__ import annotations

import importlib
import tempfile
from pathlib import Path

from .errors import InvalidInputError

#: The optional extras, by the top-level modules they provide.
EXTRAS = {"torch": "rl", "stable_baselines3": "rl", "gymnasium": "rl", "ray": "ray", "control": "control"}


class MissingExtraError(InvalidInputError):
    """An optional dependency (an extra of the package) is not installed."""


def _require(modules: tuple[str, ...], what: str) -> None:
    """Imports ``modules`` now, so that a missing extra is reported before any work starts."""
    for mod in modules:
        try:
            importlib.import_module(mod)
        except ImportError:
            extra = EXTRAS[mod]
            raise MissingExtraError(
                f"{what} needs the `{extra}` extra ({mod} is not installed); install it with: "
                f"pip install 'tailwncs[{extra}]'"
            ) from None


def _check_int(option: str, value: int, minimum: int) -> None:
    if value < minimum:
        raise InvalidInputError(f"invalid `{option}`: expected an integer >= {minimum}, got {value}")


def _writable_dir(path: str, option: str) -> Path:
    """``path`` as a directory that exists (created if needed) and accepts new files."""
    if not path:
        raise InvalidInputError(f"invalid `{option}`: expected a directory path, got ''")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InvalidInputError(f"invalid `{option}`: expected a directory, got the file {path!r}")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".tailwncs-write-check-"):
            pass
    except OSError as exc:
        raise InvalidInputError(f"invalid `{option}`: cannot write into {path!r} ({exc.strerror or exc})") from None
    return p


def _num_systems(text: str) -> int | tuple[int, int]:
    """``--num-systems``: ``M`` or ``LO-HI``."""
    try:
        parts = [int(v) for v in text.split("-")]
    except ValueError:
        parts = []
    if len(parts) not in (1, 2) or min(parts) < 1 or parts[0] > parts[-1]:
        raise InvalidInputError(f"invalid `--num-systems`: expected M or LO-HI with 1 <= LO <= HI, got {text!r}")
    return parts[0] if len(parts) == 1 else (parts[0], parts[1])
