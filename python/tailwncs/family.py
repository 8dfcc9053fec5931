"""A family of fleets: ranges from which heterogeneous fleets are drawn (issue 30).

A family states, as inclusive ``[low, high]`` ranges, how many loop classes a fleet has, each
class's plant parameters (the mountain car's gravity ``alpha``, the plant noise ``noise_var``,
the class's ``path_loss_db``), the fleet's size M (``num_systems``), its sub-channels C
(``channels``) and its fading correlation (``fading_rho``). A family file (TOML)::

    [family]
    plant = "mountain_car"
    classes = [2, 5]            # integers: drawn uniformly from 2, 3, 4, 5
    alpha = [0.001, 0.007]      # reals: drawn uniformly on the interval
    noise_var = [0.005, 0.06]
    path_loss_db = [0.0, 15.0]
    fading_rho = [0.5, 0.95]
    num_systems = [6, 32]
    channels = [1, 2]
    x0 = [-1.5, 0.0]            # every system's initial state (fixed, not drawn)

Fleet ``i`` of draw seed ``s`` is a pure function of ``(s, i)`` (numpy's PCG64 seeded with the
pair; each real rounded to :data:`DIGITS` decimals): drawing 10 fleets or 100 gives the same
first 10. Its classes are cycled to its M systems as a shipped fleet's are (class ``k`` is system
``k``, ``k + K``, ...), so M is drawn at least K.
The family the robustness section of ``tailwncs reproduce`` draws from is
``data/scenarios/family.toml`` (also ``examples/family.toml``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomllib

from ._convert import describe
from .errors import InvalidInputError
from .scenario import Scenario

#: The family's ranges: integer-valued ones and real-valued ones, each with its admissible bounds.
INT_RANGES = {"classes": (1, 64), "num_systems": (1, 10_000), "channels": (1, 64)}
REAL_RANGES = {
    "alpha": (0.0, math.inf),
    "noise_var": (0.0, math.inf),
    "path_loss_db": (-3000.0, 3000.0),
    "fading_rho": (0.0, 0.999),
}
#: Decimals a drawn value keeps (so that a drawn fleet reads, and is retyped, as its file shows it).
DIGITS = {"alpha": 6, "noise_var": 5, "path_loss_db": 2, "fading_rho": 3}
#: The plants a family may draw (their gravity is ``alpha``).
FAMILY_PLANTS = ("mountain_car",)


@dataclass(frozen=True)
class FleetDraw:
    """One drawn fleet: its loop classes (``SystemConfig`` fields each), M, C and the fading's rho."""

    index: int
    classes: tuple[dict[str, Any], ...]
    num_systems: int
    channels: int
    fading_rho: float

    def scenario(self, **fields: Any) -> Scenario:
        """The paper setting with this fleet's classes cycled to its M systems, its C and rho
        (``fields`` replace further scenario fields)."""
        base = Scenario.paper(num_systems=self.num_systems, **fields)
        systems = [self.classes[i % len(self.classes)] for i in range(self.num_systems)]
        return base.replace(systems=systems, channels=self.channels, fading_rho=self.fading_rho)

    def to_toml(self, path: Path) -> Path:
        """The fleet's classes as a fleet file (``[[systems]]``, one per class; what
        ``tailwncs design`` and the sweep's ``fleet`` axis read), written atomically."""
        import tomli_w

        tmp = path.with_suffix(".toml.tmp")
        tmp.write_text(tomli_w.dumps({"systems": [dict(c) for c in self.classes]}))
        tmp.replace(path)
        return path


@dataclass(frozen=True)
class Family:
    """Ranges of fleets (module docs); :meth:`draw` draws them."""

    plant: str = "mountain_car"
    classes: tuple[int, int] = (2, 5)
    alpha: tuple[float, float] = (0.001, 0.007)
    noise_var: tuple[float, float] = (0.005, 0.06)
    path_loss_db: tuple[float, float] = (0.0, 15.0)
    fading_rho: tuple[float, float] = (0.5, 0.95)
    num_systems: tuple[int, int] = (6, 32)
    channels: tuple[int, int] = (1, 2)
    x0: tuple[float, ...] = field(default=(-1.5, 0.0))

    def __post_init__(self) -> None:
        if self.plant not in FAMILY_PLANTS:
            raise InvalidInputError(
                f"invalid `family.plant`: expected one of {', '.join(FAMILY_PLANTS)}, got {self.plant!r}"
            )
        for name, (lo_ok, hi_ok) in {**INT_RANGES, **REAL_RANGES}.items():
            rng = getattr(self, name)
            integral = name in INT_RANGES
            ok_type = (
                isinstance(rng, tuple | list)
                and len(rng) == 2
                and all(isinstance(v, int if integral else int | float) and not isinstance(v, bool) for v in rng)
            )
            if not ok_type:
                kind = "integers" if integral else "real numbers"
                raise InvalidInputError(
                    f"invalid `family.{name}`: expected [low, high], two {kind}, got {describe(rng)}"
                )
            lo, hi = rng
            if not (math.isfinite(lo) and math.isfinite(hi)) or not (lo_ok <= lo <= hi <= hi_ok):
                raise InvalidInputError(
                    f"invalid `family.{name}`: expected {lo_ok:g} <= low <= high <= {hi_ok:g}, got [{lo}, {hi}]"
                )
        if self.num_systems[1] < self.classes[0]:
            raise InvalidInputError(
                f"invalid `family.num_systems`: expected a high of at least the fewest classes "
                f"({self.classes[0]}), got {list(self.num_systems)}"
            )
        if len(self.x0) != 2 or not all(isinstance(v, int | float) and math.isfinite(v) for v in self.x0):
            raise InvalidInputError(f"invalid `family.x0`: expected two finite reals, got {describe(self.x0)}")

    @classmethod
    def from_toml(cls, path: str | Path) -> Family:
        """The family of a file's ``[family]`` table; errors name the file and the field."""
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InvalidInputError(f"invalid `family`: cannot read family file {str(p)!r} ({exc})") from None
        table = data.get("family")
        if not isinstance(table, dict) or set(data) != {"family"}:
            raise InvalidInputError(
                f"invalid `family` in {str(p)!r}: expected one [family] table, got keys {sorted(data)}"
            )
        known = set(cls.__dataclass_fields__)
        extra = sorted(set(table) - known)
        if extra:
            raise InvalidInputError(f"invalid `family` in {str(p)!r}: unknown keys {extra} (expected {sorted(known)})")
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
        try:
            return cls(**fields)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{exc} (in {str(p)!r})") from None

    @classmethod
    def shipped(cls) -> Family:
        """The family of the robustness section (``data/scenarios/family.toml``)."""
        return cls.from_toml(Path(str(resources.files("tailwncs") / "data" / "scenarios" / "family.toml")))

    def ranges(self) -> dict[str, Any]:
        """The family's fields as a ``[family]`` table's values (what a policy's meta records)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}

    def describe(self) -> str:
        """The family in one sentence, for reports."""

        def span(name: str) -> str:
            lo, hi = getattr(self, name)
            return f"{lo:g}" if lo == hi else f"{lo:g} to {hi:g}"

        return (
            f"{span('classes')} classes of {self.plant} per fleet, each with alpha {span('alpha')}, noise variance "
            f"{span('noise_var')} and path loss {span('path_loss_db')} dB; M {span('num_systems')}, C "
            f"{span('channels')}, fading correlation rho {span('fading_rho')} (uniform draws)"
        )

    def draw_one(self, seed: int, index: int) -> FleetDraw:
        """Fleet ``index`` of draw seed ``seed`` (module docs)."""
        rng = np.random.Generator(np.random.PCG64([int(seed), int(index)]))

        def uniform(name: str) -> float:
            lo, hi = getattr(self, name)
            return round(float(lo + (hi - lo) * rng.random()), DIGITS[name])

        def integer(lo: int, hi: int) -> int:
            return int(rng.integers(lo, hi + 1))

        k = integer(*self.classes)
        classes = tuple(
            {
                "plant": self.plant,
                "alpha": uniform("alpha"),
                "noise_var": uniform("noise_var"),
                "path_loss_db": uniform("path_loss_db"),
                "x0": list(self.x0),
            }
            for _ in range(k)
        )
        lo, hi = self.num_systems
        m = integer(max(lo, k), max(hi, k))
        return FleetDraw(index, classes, m, integer(*self.channels), uniform("fading_rho"))

    def draw(self, seed: int, count: int) -> list[FleetDraw]:
        """Fleets 0 .. ``count`` - 1 of draw seed ``seed``."""
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise InvalidInputError(f"invalid `count`: expected an integer >= 0, got {describe(count)}")
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise InvalidInputError(f"invalid `seed`: expected an integer >= 0, got {describe(seed)}")
        return [self.draw_one(seed, i) for i in range(count)]
