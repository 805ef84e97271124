"""Composing a configuration (issue 8): --set overrides, extends, [plant] defaulting to [model], the new sections."""

import os

import numpy as np
import pytest

from conftest import PAPER
from offboard.config import (ConfigError, ReadingsConfig, config_to_dict, load_config, parse_override, replace)


@pytest.mark.parametrize("text, expect", [
    ("plant.mass_kg=2.5", ("plant", "mass_kg", 2.5)),
    ("model.torque_max_N_m=[50,50,50]", ("model", "torque_max_N_m", [50, 50, 50])),
    ("disturbance.kind=gust", ("disturbance", "kind", "gust")),  # a bare word is a string
    ("disturbance.kind=\"none\"", ("disturbance", "kind", "none")),
    ("readings.minus_e_term=false", ("readings", "minus_e_term", False)),
    (" noise.seed = 7 ", ("noise", "seed", 7)),
])
def test_override_values_are_read_as_toml(text, expect):
    assert parse_override(text) == expect


@pytest.mark.parametrize("text, words", [
    ("plantt.mass_kg=2.5", ["unknown section [plantt]", "known: model, plant"]),
    ("plant.mas_kg=2.5", ["[plant] has no key mas_kg", "mass_kg"]),
    ("plant.mass_kg", ["expected section.key=value"]),
    ("mass_kg=2.5", ["expected section.key=value"]),
    ("a.b.c=1", ["expected section.key=value"]),
])
def test_a_bad_override_names_what_is_wrong(text, words):
    with pytest.raises(ConfigError) as err:
        load_config(PAPER, [text])
    msg = str(err.value)
    assert "\n" not in msg and all(w in msg for w in words), msg


def test_plant_defaults_key_by_key_to_the_model():
    cfg = load_config(PAPER)
    assert cfg.plant == cfg.model or cfg.plant is cfg.model
    heavy = load_config(PAPER, ["plant.mass_kg=2.5"])
    assert heavy.plant.mass_kg == 2.5 and heavy.model.mass_kg == 2.0
    assert heavy.plant.thrust_max_N == heavy.model.thrust_max_N == 30.0
    np.testing.assert_array_equal(heavy.plant.inertia_kg_m2, heavy.model.inertia_kg_m2)
    # a [model] key the plant does not give itself is followed by the plant; one it gives is kept
    both = load_config(PAPER, ["plant.mass_kg=2.5", "model.mass_kg=2.2", "model.thrust_max_N=40"])
    assert both.model.mass_kg == 2.2 and both.plant.mass_kg == 2.5
    assert both.plant.thrust_max_N == 40.0
    assert both.overrides == ("plant.mass_kg=2.5", "model.mass_kg=2.2", "model.thrust_max_N=40")


def test_overrides_come_before_the_checks():
    with pytest.raises(ConfigError, match="rho0 must exceed rho_inf"):
        load_config(PAPER, ["envelope.rho0=[0.05, 4, 4, 4, 4, 4]"])
    with pytest.raises(ConfigError, match=r"\[plant\] saturation limits must be > 0"):
        load_config(PAPER, ["plant.thrust_max_N=0"])
    with pytest.raises(ConfigError, match="torque_max_N_m must have 3 entries"):
        load_config(PAPER, ["model.torque_max_N_m=[50,50]"])
    with pytest.raises(ConfigError, match="kind must be one of paper, none, gust"):
        load_config(PAPER, ["disturbance.kind=wind"])
    with pytest.raises(ConfigError, match="must be a finite number"):
        load_config(PAPER, ["plant.mass_kg=nan"])


def test_effective_config_shows_the_overrides():
    d = config_to_dict(load_config(PAPER, ["plant.mass_kg=2.5", "disturbance.scale=2"]))
    assert d["overrides"] == ["plant.mass_kg=2.5", "disturbance.scale=2"]
    assert d["plant"]["mass_kg"] == 2.5 and d["model"]["mass_kg"] == 2.0
    assert d["disturbance"]["scale"] == 2.0 and d["disturbance"]["kind"] == "paper"
    assert set(d) >= {"plant", "disturbance", "noise", "readings", "outcome", "airframe", "ssnn"}


def _child(tmp_path, name, text, base=PAPER):
    rel = os.path.relpath(base, tmp_path)
    p = tmp_path / name
    p.write_text(f'extends = "{rel}"\n' + text)
    return p


def test_extends_lays_a_small_file_over_its_base(tmp_path):
    frame = _child(tmp_path, "heavy.toml", '[airframe]\nname = "heavy"\n\n[plant]\nmass_kg = 2.5\n\n'
                                           "[model]\nthrust_max_N = 40.0\n")
    cfg = load_config(frame)
    assert cfg.airframe.name == "heavy" and cfg.plant.mass_kg == 2.5 and cfg.model.mass_kg == 2.0
    assert cfg.model.thrust_max_N == 40.0 and cfg.plant.thrust_max_N == 40.0
    assert cfg.model.arm_length_m == 0.2 and cfg.ssnn.kw1 == 300.0, "every other key is the base's"
    # a chain, and --set on top
    sub = _child(tmp_path, "heavier.toml", "[plant]\nmass_kg = 3.0\n", base=frame)
    cfg = load_config(sub, ["model.thrust_max_N=45"])
    assert cfg.plant.mass_kg == 3.0 and cfg.airframe.name == "heavy" and cfg.model.thrust_max_N == 45.0


def test_extends_errors_name_the_file(tmp_path):
    bad = _child(tmp_path, "bad.toml", "[model]\nmas_kg = 3\n")
    with pytest.raises(ConfigError, match=r"bad.toml: \[model\] has unknown key\(s\) mas_kg"):
        load_config(bad)
    missing = tmp_path / "orphan.toml"
    missing.write_text('extends = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match="cannot read config .*nowhere.toml .extended by"):
        load_config(missing)
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('extends = "b.toml"\n')
    b.write_text('extends = "a.toml"\n')
    with pytest.raises(ConfigError, match="makes a cycle"):
        load_config(a)


def test_moved_scenario_keys_say_where_they_went(tmp_path):
    p = tmp_path / "old.toml"
    p.write_text(PAPER.read_text().replace("log_decimation = 10", "log_decimation = 10\ndisturbance = false"))
    with pytest.raises(ConfigError, match=r"\[scenario\] disturbance has moved to \[disturbance\] kind"):
        load_config(p)


def test_optional_sections_take_their_defaults(tmp_path):
    text = PAPER.read_text()
    for section in ("[disturbance]", "[noise]", "[readings]", "[outcome]", "[airframe]", "[plant]"):
        head, _, rest = text.partition("\n" + section)
        nxt = rest.find("\n[")
        text = head + "\n" + (rest[nxt + 1:] if nxt >= 0 else "")
    p = tmp_path / "bare.toml"
    p.write_text(text)
    bare, paper = load_config(p), load_config(PAPER)
    for section in ("disturbance", "noise", "readings", "outcome", "airframe"):
        assert config_to_dict(bare)[section] == config_to_dict(paper)[section], section
    assert bare.plant is bare.model and bare.readings == ReadingsConfig()


def test_replace_keeps_the_plant_following_the_model(cfg):
    tight = replace(cfg, model__thrust_max_N=21.0)
    assert tight.plant.thrust_max_N == 21.0
    heavy = replace(cfg, plant__mass_kg=2.5)
    assert heavy.plant.mass_kg == 2.5 and heavy.model.mass_kg == 2.0
    both = replace(heavy, model__thrust_max_N=40.0)
    assert both.plant.mass_kg == 2.5 and both.plant.thrust_max_N == 40.0


@pytest.mark.parametrize("text, blamed", [
    ("plant.mass_kg=abc", "--set plant.mass_kg=abc: [plant] mass_kg must be a finite number"),
    ("model.torque_max_N_m=[50,50]", "--set model.torque_max_N_m=[50,50]: [model] torque_max_N_m must have 3"),
    ("disturbance.kind=wind", "--set disturbance.kind=wind: [disturbance] kind must be one of"),
    ("service.ardupilot_hold=alt_hold",
     "--set service.ardupilot_hold=alt_hold: [service] ardupilot_hold must be one of brake, loiter, got 'alt_hold'"),
    ("plant.mass_kg=-1", "--set plant.mass_kg=-1 (on "),  # a check across keys: the --set of its section
    ("disturbance.seed=-3", "--set disturbance.seed=-3 (on "),  # ... or of the key it names
])
def test_a_bad_set_is_blamed_on_the_set_not_on_the_file(text, blamed):
    with pytest.raises(ConfigError) as err:
        load_config(PAPER, ["plant.arm_length_m=0.3", text])
    msg = str(err.value)
    assert msg.startswith(blamed), msg
    assert "arm_length_m" not in msg, "a good --set is not blamed"


def test_a_bad_file_value_is_still_blamed_on_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "%s"\n[plant]\nmass_kg = -1.0\n' % PAPER)
    with pytest.raises(ConfigError) as err:
        load_config(bad, ["disturbance.scale=2"])
    assert str(err.value).startswith(f"{bad}: [plant] mass and inertia must be > 0"), str(err.value)


def test_the_ardupilot_hold_is_brake_unless_chosen():
    """ArduCopter's hand-back hold: BRAKE by default (it needs no pilot), LOITER for a vehicle with one."""
    assert load_config(PAPER).service.ardupilot_hold == "brake"
    assert load_config(PAPER, ["service.ardupilot_hold=loiter"]).service.ardupilot_hold == "loiter"
