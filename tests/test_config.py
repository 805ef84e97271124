"""The one config loader: clear errors, every Table 1 value present."""

import pytest

from offboard.config import ConfigError, load_config, config_to_dict


def test_paper_values(cfg):
    assert cfg.model.mass_kg == 2.0 and list(cfg.model.inertia_kg_m2) == [1.25, 1.25, 2.5]
    assert list(cfg.envelope.rho0) == [4.0] * 6 and list(cfg.envelope.rho_inf) == [0.1] * 6
    assert cfg.envelope.ks1 == 2.5 and cfg.envelope.ks2 == 0.01
    assert list(cfg.filter.time_constant_s) == [0.1, 0.1, 0.1, 0.02, 0.02, 0.02]
    assert list(cfg.controller.ka3) == [20.0] * 3 and cfg.controller.q2 == 3.0
    assert cfg.ssnn.kw1 == 300 and cfg.ssnn.split_threshold_G == 0.8 and cfg.ssnn.delete_threshold_P == 0.3
    assert cfg.ssnn.initial_neurons == 21 and cfg.ssnn.width == 0.5
    assert cfg.ftdo.L1 == 0.002 and cfg.ftdo.kt2 == 20.0
    d = config_to_dict(cfg)
    assert d["model"]["thrust_max_N"] == cfg.model.thrust_max_N


def _write(tmp_path, text):
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def _paper_text():
    from pathlib import Path

    return (Path(__file__).resolve().parents[1] / "configs" / "paper.toml").read_text()


def test_unknown_key_is_named(tmp_path):
    p = _write(tmp_path, _paper_text().replace("mass_kg = 2.0", "mass_kg = 2.0\nmas_kg = 3"))
    with pytest.raises(ConfigError, match=r"\[model\] has unknown key\(s\) mas_kg"):
        load_config(p)


def test_wrong_length_and_type(tmp_path):
    p = _write(tmp_path, _paper_text().replace("inertia_kg_m2 = [1.25, 1.25, 2.5]", "inertia_kg_m2 = [1.25, 1.25]"))
    with pytest.raises(ConfigError, match="inertia_kg_m2 must have 3 entries"):
        load_config(p)
    p = _write(tmp_path, _paper_text().replace("initial_neurons = 21", "initial_neurons = 21.5"))
    with pytest.raises(ConfigError, match="initial_neurons must be an integer"):
        load_config(p)


def test_garbled_rho_ordering_is_rejected(tmp_path):
    p = _write(tmp_path, _paper_text().replace("rho0 = [4.0, 4.0, 4.0, 4.0, 4.0, 4.0]",
                                               "rho0 = [0.05, 4.0, 4.0, 4.0, 4.0, 4.0]"))
    with pytest.raises(ConfigError, match="rho0 must exceed rho_inf"):
        load_config(p)


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[model\nmass_kg = 2"))
