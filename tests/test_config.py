"""Config loading, overrides and validation: every bad case fails with a message naming the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from learngame.config import ConfigError, DistributionConfig, GameConfig, load_config, load_game_config


@pytest.mark.parametrize(
    ("overrides", "key", "fragment"),
    [
        (["scenario.bogus=1"], "scenario.bogus", "unknown key"),
        (["nonsense=1"], "nonsense", "unknown key"),
        (["pursuer.stratgy=rhc"], "pursuer.stratgy", "unknown key"),
        (["scenario.eps=0"], "scenario.eps", "> 0"),
        (["scenario.r_o=-1"], "scenario.r_o", "> 0"),
        (["scenario.dt=0"], "scenario.dt", "> 0"),
        (["scenario.t_max=-3"], "scenario.t_max", "> 0"),
        (["scenario.u_c=0.5"], "scenario.u_c", "u_c > v_c"),
        (["scenario.v_c=1.0"], "scenario.u_c", "u_c > v_c"),
        (["scenario.dt=.inf"], "scenario.dt", "finite"),
        (["scenario.x_w0=[1, .nan]"], "scenario.x_w0", "finite"),
        (["scenario.Q=-1"], "scenario.Q", "PSD"),
        (["scenario.uncertainty=[rho_1, rho_2]", "scenario.Q=[[1, 2], [2, 1]]"], "scenario.Q", "positive semi-definite"),
        (["scenario.uncertainty=[rho_1, rho_2]", "scenario.Q=[[1, 0], [1, 1]]"], "scenario.Q", "symmetric"),
        (["scenario.Q=[[1, 0], [0, 1]]"], "scenario.Q", "1x1"),
        (["scenario.uncertainty=[rho_1, heading]"], "scenario.uncertainty", "not mixed"),
        (["scenario.x_p0=[2, 1]"], "scenario.x_p0", "inside the obstacle"),
        (["scenario.x_e0=[2.2, 1.2]"], "scenario.x_e0", "inside the obstacle"),
        (["scenario.x_e0=[0.1, 0]"], "scenario.x_e0", "capture radius"),
        (["scenario.relevance=sigmoid"], "scenario.relevance", "unknown"),
        (["scenario.event_mode=sometimes"], "scenario.event_mode", "discrete"),
        (["scenario.rho={speed: 0.3}"], "scenario.rho", "heading_deg"),
        (["scenario.eps=abc"], "scenario.eps", "number"),
        (["dtype=float16"], "dtype", "float32"),
        (["distribution.Q=[2, 1]"], "distribution.Q", "low must be <= high"),
    ],
)
def test_bad_values_fail_with_a_message_naming_the_key(overrides, key, fragment):
    with pytest.raises(ConfigError) as err:
        load_game_config(None, overrides)
    msg = str(err.value)
    assert msg.startswith(key + ":") or msg.startswith(key + "."), msg
    assert fragment in msg, msg


def test_overrides_yaml_values_and_polar_velocity():
    cfg = load_game_config(None, [
        "scenario.uncertainty=[heading]", "scenario.Q=2.5",
        "scenario.rho_bar={speed: 0.3, heading_deg: 180}", "scenario.rho={speed: 0.3, heading_deg: -150}",
        "pursuer.settings.N=5",
    ])
    assert cfg.scenario.polar
    assert cfg.scenario.Q_matrix() == [[0.0, 0.0], [0.0, 2.5]]
    r = cfg.scenario.rho.cartesian()
    assert math.isclose(r[0], 0.3 * math.cos(math.radians(-150))) and math.isclose(r[1], -0.15)
    assert cfg.pursuer.settings == {"N": 5}


def test_Q_matrix_is_embedded_over_the_uncertain_parameters():
    cfg = load_game_config(None, ["scenario.uncertainty=[rho_2, rho_1]", "scenario.Q=[[2, 0.5], [0.5, 1]]"])
    assert cfg.scenario.Q_matrix() == [[1.0, 0.5], [0.5, 2.0]]


def test_yaml_inherit_and_unknown_file(tmp_path: Path):
    (tmp_path / "base.yaml").write_text("scenario:\n  dt: 0.2\n  eps: 0.4\nseed: 3\n")
    (tmp_path / "child.yaml").write_text("inherit: base.yaml\nscenario:\n  dt: 0.05\n")
    cfg = load_config(GameConfig, tmp_path / "child.yaml", ["seed=7"])
    assert (cfg.scenario.dt, cfg.scenario.eps, cfg.seed) == (0.05, 0.4, 7)
    with pytest.raises(ConfigError, match="not found"):
        load_game_config(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("scenario: [1, 2\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_game_config(tmp_path / "bad.yaml")


def test_every_shipped_game_config_loads():
    root = Path(__file__).resolve().parents[1] / "configs"
    files = [root / "default.yaml", root / "distribution.yaml", *sorted((root / "paper").glob("*.yaml"))]
    for path in files:
        assert path.is_file(), path
        load_game_config(path)


def test_distribution_defaults_are_valid():
    DistributionConfig().validate()
