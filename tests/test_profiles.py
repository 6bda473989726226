"""Method-owned profile fields: a family declares them next to its code, with per-profile values and a
range; suites, the command line and code reach them by key or dotted name; hashes cover them."""

from __future__ import annotations

from pathlib import Path

import pytest

from scrbench import ProfileField, declare_fields
from scrbench.benchmark.suites import parse_settings, parse_suite
from scrbench.errors import DataError, ScrbenchError
from scrbench.methods.profiles import FAMILIES, field_keys, get_profile


@pytest.fixture
def toy_family():
    """A family declared at run time, as a plugin's module does at import."""
    fields = declare_fields("toy-family", ProfileField("power", 1.0, cpu=2.0, low=0.0, high=4.0, doc="a power"),
                            ProfileField("mode", "a", quick="b", choices=("a", "b"), hashed=False))
    yield fields
    FAMILIES.unregister("toy-family")


def test_builtin_families_own_their_fields_under_their_old_flat_keys():
    cpu = get_profile("cpu")
    assert cpu.of("egfs").as_dict() == {"epochs": 120, "round_epochs": 30, "alpha": 10.0, "tau": 0.1,
                                        "expander": "segments"}
    assert cpu.of("ace").epochs == 100 and get_profile("paper").of("ace").epochs == 16
    assert (cpu.egfs_epochs, cpu.epochs, cpu.mask_expander) == (120, 100, "segments")  # flat names still read
    assert {"epochs", "egfs_epochs", "egfs_prompt_fraction", "mask_expander"} <= set(field_keys())


def test_a_dotted_name_and_the_flat_key_are_one_setting():
    dotted = get_profile("cpu").override(**{"egfs.tau": 0.2})
    flat = get_profile("cpu").override(egfs_prompt_fraction=0.2)
    assert dotted == flat and dotted.of("egfs").tau == 0.2
    assert dotted.overrides == ("egfs_prompt_fraction",)  # recorded by key, as before
    assert dotted.identity(("egfs",))["egfs_prompt_fraction"] == 0.2
    with pytest.raises(ScrbenchError, match="set twice"):
        get_profile("cpu").override(**{"egfs.tau": 0.2, "egfs_prompt_fraction": 0.3})


def test_family_values_are_checked_and_unknown_names_refused():
    with pytest.raises(ScrbenchError, match=r"profile field egfs.tau must be in \[1e-06, 1\], got 2"):
        get_profile("cpu").override(**{"egfs.tau": 2})
    with pytest.raises(ScrbenchError, match="profile field egfs_epochs must be an int"):
        get_profile("cpu").replace(egfs_epochs="many")
    with pytest.raises(ScrbenchError, match=r"unknown profile field\(s\): egfs.taus"):
        get_profile("cpu").override(**{"egfs.taus": 0.2})
    with pytest.raises(ScrbenchError, match="no profile fields declared by method family 'nope'"):
        get_profile("cpu").of("nope")


def test_a_declared_family_has_per_profile_defaults_and_enters_only_its_readers_hash(toy_family):
    assert [f.key for f in toy_family] == ["toy-family.power", "toy-family.mode"]
    assert [get_profile(p).of("toy-family").power for p in ("paper", "cpu", "quick")] == [1.0, 2.0, 1.0]
    assert get_profile("quick").of("toy-family").mode == "b"
    changed = get_profile("cpu").override(**{"toy-family.power": 3.0})
    assert changed.identity(("toy-family",))["toy-family.power"] == 3.0
    assert "toy-family.mode" not in changed.identity(("toy-family",))  # not hashed: resolved elsewhere
    assert changed.identity(("ace", "egfs")) == get_profile("cpu").identity(("ace", "egfs"))
    with pytest.raises(ScrbenchError, match="must be one of a, b"):
        changed.override(**{"toy-family.mode": "c"})


def test_bad_declarations_are_one_line(toy_family):
    with pytest.raises(ScrbenchError, match="already registered"):
        declare_fields("toy-family", ProfileField("power", 0.5))
    assert declare_fields("toy-family", *[ProfileField(f.name, f.paper, cpu=f.cpu, quick=f.quick, low=f.low,
                                                        high=f.high, choices=f.choices, doc=f.doc, hashed=f.hashed)
                                          for f in toy_family]) == toy_family  # the same again: a no-op
    for bad, problem in [(ProfileField("x", 5, cpu=-1, low=0), "must be in"),
                         (ProfileField("x", [1]), "must be a bool, int, float or str"),
                         (ProfileField("x y", 1), "must be an identifier"),
                         (ProfileField("x", 1, key="epochs"), "already family 'ace'"),
                         (ProfileField("x", 1, key="image_height"), "is a common profile field")]:
        with pytest.raises(ScrbenchError, match=problem):
            declare_fields("bad-family", bad)
    assert "bad-family" not in FAMILIES


def test_a_suite_reaches_family_fields_by_sub_table_or_dotted_name(tmp_path: Path):
    path = tmp_path / "s.toml"
    data = {"name": "s", "methods": ["egfs"], "scenes": ["synthetic:outdoor"],
            "profile_overrides": {"epochs": 3, "egfs": {"tau": 0.2, "round_epochs": 2}}}
    suite = parse_suite(data, path)
    assert suite.profile_overrides == {"epochs": 3, "egfs.tau": 0.2, "egfs.round_epochs": 2}
    data["profile_overrides"] = {"egfs": {"tau": 5.0}}
    with pytest.raises(DataError, match=r"egfs\.tau must be in"):
        parse_suite(data, path)


def test_command_line_settings_are_toml_values_or_text():
    assert parse_settings(["epochs=5", "egfs.tau=0.2", "cpu_bf16=false", "egfs.expander=points"], "--set") == {
        "epochs": 5, "egfs.tau": 0.2, "cpu_bf16": False, "egfs.expander": "points"}
    with pytest.raises(ScrbenchError, match="expected FIELD=VALUE"):
        parse_settings(["epochs"], "--set")
