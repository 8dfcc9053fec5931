"""Families of fleets (issue 30): draws that depend on (seed, index) only, within the stated
ranges, and bad families refused by name."""

from __future__ import annotations

from pathlib import Path

import pytest

import tailwncs
from tailwncs.errors import InvalidInputError
from tailwncs.family import DIGITS, Family

ROOT = Path(__file__).resolve().parents[1]


def test_draws_are_a_function_of_seed_and_index_within_the_ranges() -> None:
    fam = Family.shipped()
    many, few = fam.draw(1, 40), fam.draw(1, 5)
    assert many[:5] == few and fam.draw_one(1, 3) == many[3]
    assert fam.draw(2, 5) != few  # another seed, other fleets
    for d in many:
        assert fam.classes[0] <= len(d.classes) <= fam.classes[1]
        assert max(fam.num_systems[0], len(d.classes)) <= d.num_systems <= fam.num_systems[1]
        assert fam.channels[0] <= d.channels <= fam.channels[1]
        assert fam.fading_rho[0] <= d.fading_rho <= fam.fading_rho[1]
        for c in d.classes:
            for name in ("alpha", "noise_var", "path_loss_db"):
                lo, hi = getattr(fam, name)
                assert lo <= c[name] <= hi and round(c[name], DIGITS[name]) == c[name]
    # Over 40 fleets every integer of the small ranges shows up.
    assert {len(d.classes) for d in many} == set(range(fam.classes[0], fam.classes[1] + 1))
    assert {d.channels for d in many} == {1, 2}


def test_a_drawn_fleet_is_a_scenario_and_a_fleet_file(tmp_path: Path) -> None:
    d = Family.shipped().draw_one(2, 0)
    sc = d.scenario()
    k = len(d.classes)
    assert sc.num_systems == d.num_systems and sc.channels == d.channels and sc.fading_rho == d.fading_rho
    for i, s in enumerate(sc.systems):
        c = d.classes[i % k]
        assert (s.alpha, s.noise_var, s.path_loss_db) == (c["alpha"], c["noise_var"], c["path_loss_db"])
    path = d.to_toml(tmp_path / "f.toml")
    assert [s.alpha for s in tailwncs.Scenario.from_toml(path).systems] == [c["alpha"] for c in d.classes]


def test_the_example_family_is_the_shipped_one() -> None:
    assert Family.from_toml(ROOT / "examples" / "family.toml") == Family.shipped()


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("[family]\nclasses = [5, 2]", "family.classes"),
        ("[family]\nclasses = [2.5, 3]", "family.classes"),
        ("[family]\nalpha = [0.001]", "family.alpha"),
        ("[family]\nnoise_var = [-1.0, 0.1]", "family.noise_var"),
        ("[family]\nfading_rho = [0.5, 1.0]", "family.fading_rho"),
        ("[family]\nnum_systems = [1, 1]\nclasses = [2, 3]", "family.num_systems"),
        ('[family]\nplant = "cart_pole"', "family.plant"),
        ("[family]\ncolour = 1", "unknown keys ['colour']"),
        ("classes = [2, 3]", "one [family] table"),
        ("[family\n", "cannot read family file"),
    ],
)
def test_bad_families_are_refused_by_name(tmp_path: Path, text: str, field: str) -> None:
    path = tmp_path / "family.toml"
    path.write_text(text)
    with pytest.raises(InvalidInputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        Family.from_toml(path)


def test_bad_draw_arguments_are_refused_by_name() -> None:
    with pytest.raises(InvalidInputError, match="`count`"):
        Family.shipped().draw(1, -1)
    with pytest.raises(InvalidInputError, match="`seed`"):
        Family.shipped().draw(-1, 2)
