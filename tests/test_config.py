"""The one configuration of the three stages, from TOML (issue 4)."""

from __future__ import annotations

import tomllib

import pytest

from occlupose.cli import main
from occlupose.config import COMMENTS, ConfigError, config_from_dict, defaults_toml, load_config
from occlupose.filters import PRESETS
from occlupose.tracker import TrackerConfig


def test_the_printed_defaults_read_back_as_the_defaults():
    config = config_from_dict(tomllib.loads(defaults_toml()))
    assert config == TrackerConfig()
    assert config.grid.hmm.alpha == 0.01 and config.grid.hmm.gamma == 0.4


def test_every_parameter_has_a_one_line_comment():
    text = defaults_toml()
    body = [line for line in text.splitlines() if line and not line.startswith(("[", "#"))]
    assert all(" # " in line for line in body)
    assert sum(len(v) for v in COMMENTS.values()) == len(body) + text.count(" = (unset)")


def test_values_are_applied(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[hmm]\npsi = 1e-10\n[tracker]\nmethod = 'apf'\nn_particles = 50\n[likelihood]\nsubsample = 2\n")
    config = load_config(path)
    assert config.grid.hmm.psi == 1e-10 and config.method == "apf" and config.n_particles == 50
    assert config.likelihood.subsample == 2 and config.filter_settings().n_particles == 50
    path.write_text("[tracker]\nmethod = 'apf'\nsurvival = 0.25\n")
    assert load_config(path).filter_settings().survival == 0.25
    path.write_text("[tracker]\nsurvival = 0\n")  # 0: the method's preset
    assert load_config(path).survival is None and load_config(path).filter_settings() == PRESETS["ours"]


@pytest.mark.parametrize("text, match", [
    ("[hmm]\ndelta = 0.1\n", r"\[hmm\]: unknown key 'delta'"),
    ("[hmm]\nalpha = 2.0\n", r"\[hmm\]: Expected alpha a probability"),
    ("[labelling]\nmin_cells = 'many'\n", r"\[labelling\]: 'min_cells' must be int, got str"),
    ("[tracker]\nmethod = 'kalman'\n", r"\[tracker\]: Expected 'method' to be ours, apf or ps, got 'kalman'"),
    ("[camera]\nfx = 1\n", r"unknown section \[camera\]"),
    ("[occlusion]\nhidden_fraction = 1.5\n", r"\[occlusion\]: Expected hidden_fraction"),
    ("[tracker]\nsurvival = 1.5\n", r"\[tracker\]: Expected survival in \(0, 1\)"),
    ("[tracker]\nmethod = 'ps'\nsurvival = 0.3\n", r"Expected no survival for 'ps'"),
])
def test_bad_configurations_name_the_key(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def test_cli_prints_the_defaults(capsys):
    assert main(["config", "--defaults"]) == 0
    assert "[hmm]" in capsys.readouterr().out


def test_a_gigantic_integer_is_a_config_error_not_a_bare_value_error(tmp_path):
    path = tmp_path / "huge.toml"
    path.write_text("[labelling]\nmin_cells = " + "9" * 5000 + "\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(path)


def test_the_occlusion_aware_pixels_go_with_occlusion_handling():
    """They are occlusion handling: OURS has them unless turned off (the paper's function), the
    paper's baselines never; occlusion_handling gives a baseline both levels."""
    for method, on in (("ours", True), ("apf", False), ("ps", False)):
        config = config_from_dict({"tracker": {"method": method}})
        assert config.likelihood.occlusion_aware is True and config.likelihood_params.occlusion_aware is on
        assert config.likelihood_params.soft_silhouette and config.likelihood_params.subsample == config.likelihood.subsample
        off = config_from_dict({"tracker": {"method": method}, "likelihood": {"occlusion_aware": False}})
        assert off.likelihood_params.occlusion_aware is False
    handled = config_from_dict({"tracker": {"method": "ps", "occlusion_handling": True}})
    assert handled.likelihood_params.occlusion_aware is True
    with pytest.raises(ConfigError, match=r"\[likelihood\]: 'occlusion_aware' must be bool, got int 1"):
        config_from_dict({"likelihood": {"occlusion_aware": 1}})


def test_a_file_that_sets_one_key_keeps_every_other_default_of_the_tracker():
    """A [tracker] section alone used to reset the likelihood to LikelihoodParams' own defaults
    (the paper's function), silently turning the tracker's extensions off."""
    from occlupose.config import config_from_dict
    from occlupose.tracker import TrackerConfig

    config = config_from_dict({"tracker": {"n_particles": 400}})
    assert config.n_particles == 400
    assert config.likelihood == TrackerConfig().likelihood and config.likelihood_params.occlusion_aware
    assert config.grid == TrackerConfig().grid and config.occlusion == TrackerConfig().occlusion
    assert config_from_dict({"likelihood": {"subsample": 8}}).likelihood.soft_silhouette


def test_the_example_configurations_load_and_change_only_what_they_say():
    from pathlib import Path

    examples = Path(__file__).resolve().parent.parent / "examples"
    fast = load_config(examples / "fast.toml")
    assert fast.likelihood.subsample == 8
    assert fast.likelihood.soft_silhouette and fast.likelihood_params.occlusion_aware and fast.method == TrackerConfig().method
    paper = load_config(examples / "paper_likelihood.toml")
    assert not paper.likelihood.soft_silhouette and not paper.likelihood_params.occlusion_aware and paper.handles_occlusion
    assert paper.likelihood.subsample == TrackerConfig().likelihood.subsample
