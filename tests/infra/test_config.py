"""Config loading, overrides and validation: every bad case fails with a message naming the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from learngame.game.config import DistributionConfig, GameConfig, load_game_config
from learngame.infra.config import ConfigError, load_config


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
    root = Path(__file__).resolve().parents[2] / "configs"
    files = [root / "default.yaml", root / "distribution.yaml", *sorted((root / "paper").glob("*.yaml"))]
    for path in files:
        assert path.is_file(), path
        load_game_config(path)


def test_distribution_defaults_are_valid():
    DistributionConfig().validate()


# ------------------------------------------------------------------------------------ hostile inputs


def _cli_error(capsys, *args: str) -> str:
    from learngame.cli import main

    assert main(list(args)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err.split(": error: ", 1)[1]


def test_alias_bombs_are_refused_quickly_with_a_short_message(tmp_path):
    import time

    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [{', '.join([f'*{prev}'] * 9)}]")
    lines.append("scenario: {dt: *i}")
    text = "\n".join(lines) + "\n"
    assert len(text) < 500  # a few hundred bytes that would expand to 9^9 = 387M strings
    (tmp_path / "bomb.yaml").write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"bomb.yaml: YAML expands to more than 100000 values") as e:
        load_game_config(tmp_path / "bomb.yaml")
    assert time.perf_counter() - t0 < 2.0 and len(str(e.value)) < 300
    with pytest.raises(ConfigError, match="scenario.x_w0: YAML expands"):  # also in --set values
        load_game_config(None, ["scenario.x_w0=" + _bomb_flow(7)])
    # a small alias is fine, and a long bad value is quoted shortened
    (tmp_path / "alias.yaml").write_text("scenario: {x_w0: &p [2.0, 1.5], x_p0: [0, 0]}\nseed: 1\n")
    assert load_game_config(tmp_path / "alias.yaml").scenario.x_w0 == (2.0, 1.5)
    with pytest.raises(ConfigError) as e:
        load_game_config(None, ["scenario.relevance=" + "x" * 100_000])
    assert len(str(e.value)) < 400 and "..." in str(e.value) and str(e.value).startswith("scenario.relevance:")


def _bomb_flow(levels: int) -> str:
    """``[&a0 [0,...], &a1 [*a0 x 10], ...]``: 10**levels values in one line of YAML."""
    parts = ["&a0 [" + ",".join(["0"] * 10) + "]"]
    for k in range(1, levels):
        parts.append(f"&a{k} [" + ",".join([f"*a{k - 1}"] * 10) + "]")
    return "[" + ", ".join(parts) + "]"


@pytest.mark.parametrize("text", [
    "a: " + "[" * 20000 + "]" * 20000 + "\n",
    "a: " + "{a: " * 5000 + "1" + "}" * 5000 + "\n",
    "".join(" " * i + "k:\n" for i in range(200)) + " " * 200 + "x: 1\n",
])
def test_deep_nesting_is_one_clear_error_not_a_recursion_error(tmp_path, text):
    (tmp_path / "deep.yaml").write_text(text)
    with pytest.raises(ConfigError, match=r"deep.yaml: YAML nested deeper than 64 levels \(line \d+\)"):
        load_game_config(tmp_path / "deep.yaml")


def test_inherit_cycles_and_bad_inherit_values(tmp_path):
    (tmp_path / "self.yaml").write_text("inherit: self.yaml\nseed: 1\n")
    with pytest.raises(ConfigError, match=r"self.yaml: inherit cycle \(self.yaml -> self.yaml\)"):
        load_game_config(tmp_path / "self.yaml")
    (tmp_path / "a.yaml").write_text("inherit: b.yaml\n")
    (tmp_path / "b.yaml").write_text("inherit: a.yaml\n")
    with pytest.raises(ConfigError, match=r"inherit cycle \(a.yaml -> b.yaml -> a.yaml\)"):
        load_game_config(tmp_path / "a.yaml")
    (tmp_path / "num.yaml").write_text("inherit: [1, 2]\n")
    with pytest.raises(ConfigError, match=r"num.yaml: inherit: expected a file name, got \[1, 2\]"):
        load_game_config(tmp_path / "num.yaml")
    for i in range(40):  # a long, acyclic chain
        (tmp_path / f"c{i}.yaml").write_text(f"inherit: c{i + 1}.yaml\n")
    (tmp_path / "c40.yaml").write_text("seed: 3\n")
    with pytest.raises(ConfigError, match="inherit chain longer than 32 files"):
        load_game_config(tmp_path / "c0.yaml")
    assert load_game_config(tmp_path / "c20.yaml").seed == 3


def test_yaml_syntax_binary_and_folder_errors_are_one_line_naming_the_file(tmp_path, capsys):
    (tmp_path / "bad.yaml").write_text("scenario: [1, 2\n")
    msg = _cli_error(capsys, "simulate", "--config", str(tmp_path / "bad.yaml"))
    assert msg == f"{tmp_path / 'bad.yaml'}: invalid YAML at line 2, column 1: expected ',' or ']', but got '<stream end>'"
    (tmp_path / "bin.yaml").write_bytes(bytes(range(200, 256)) * 4)
    msg = _cli_error(capsys, "simulate", "--config", str(tmp_path / "bin.yaml"))
    assert msg == f"{tmp_path / 'bin.yaml'}: not a UTF-8 text (YAML) file (byte 0xc8 at offset 0)"
    (tmp_path / "nul.yaml").write_bytes(b"seed: 1\x00\n")
    assert _cli_error(capsys, "simulate", "--config", str(tmp_path / "nul.yaml")).startswith(
        f"{tmp_path / 'nul.yaml'}: invalid YAML")
    assert _cli_error(capsys, "simulate", "--config", str(tmp_path)) == f"{tmp_path}: is a folder, not a config file"
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    assert "top level must be a mapping" in _cli_error(capsys, "simulate", "--config", str(tmp_path / "list.yaml"))


@pytest.mark.parametrize(("overrides", "key", "fragment"), [
    (["seed=99999999999999999999999"], "seed", "integer out of range"),
    (["seed=-9223372036854775809"], "seed", "integer out of range"),
    (["scenario.t_max=0.05"], "scenario.t_max", "must be >= dt (at least one step), got t_max=0.05 < dt=0.1"),
    (["scenario.dt=1e-7"], "scenario.dt", "is 2e+08 steps, more than scenario.max_steps = 10000"),
    (["scenario.max_steps=0"], "scenario.max_steps", "integer >= 1"),
    (["distribution={}", "distribution.rho_dev=[0, .nan]"], "distribution.rho_dev", "finite"),
    (["distribution={}", "distribution.rho_bar_heading_deg=[-.inf, 180]"], "distribution.rho_bar_heading_deg", "finite"),
    (["distribution={}", "distribution.Q=[0, .inf]"], "distribution.Q", "finite"),
    (["distribution={}", "distribution.Q_zero_prob=.nan"], "distribution.Q_zero_prob", "finite"),
    (["distribution={}", "distribution.min_separation=-0.5"], "distribution.min_separation", "must be >= 0"),
    (["distribution={}", "distribution.x_e0.low=[.nan, 0]"], "distribution.x_e0.low", "finite"),
    (["distribution={}", "distribution.rho_dev=[-0.1, 0.1]"], "distribution.rho_dev", "must be >= 0"),
    (["distribution={}", "distribution.uncertainty_models=[[rho_1, rho_1]]"], "distribution.uncertainty_models[0]",
     "distinct"),
    (["scenario.eps='abc'"], "scenario.eps", "got 'abc'"),
])
def test_more_bad_values_name_their_key(overrides, key, fragment):
    with pytest.raises(ConfigError) as err:
        load_game_config(None, overrides)
    msg = str(err.value)
    assert msg.startswith(key + ":"), msg
    assert fragment in msg, msg


def test_raising_max_steps_allows_long_games():
    cfg = load_game_config(None, ["scenario.dt=0.001", "scenario.max_steps=20000"])
    assert cfg.scenario.max_steps == 20000


def test_cli_keeps_quotes_and_generate_names_the_full_key(capsys):
    config = str(Path(__file__).resolve().parents[2] / "configs" / "generate.yaml")
    assert _cli_error(capsys, "simulate", "--set", "scenario.eps='abc'") == "scenario.eps: expected a number, got 'abc'"
    msg = _cli_error(capsys, "generate", "--config", config, "--set", "game.pursuer.strategy=nope", "--out", "unused")
    assert msg.startswith("game.pursuer.strategy: unknown strategy 'nope'")
    msg = _cli_error(capsys, "generate", "--config", config, "--set", "game.pursuer.settings.N=0", "--out", "unused")
    assert msg.startswith("game.pursuer.settings.N: must be >= 1")


@pytest.mark.parametrize(("args", "expected"), [
    (["--pursuer", "rhc", "--set", "pursuer.settings.N=0"], "pursuer.settings.N: must be >= 1, got 0"),
    (["--pursuer", "rhc", "--set", "pursuer.settings.N=ten"], "pursuer.settings.N: expected an integer, got 'ten'"),
    (["--pursuer", "rhc", "--set", "pursuer.settings.bogus=1"], "pursuer.settings.bogus: unknown key"),
    (["--pursuer", "pure_pursuit", "--set", "pursuer.settings.N=3"], "pursuer.settings.N: PurePursuit takes no settings"),
    (["--evader", "rhc", "--set", "evader.settings={N: 0}"], "evader.settings.N: must be >= 1"),
    (["--evader", "rhc", "--set", "evader.settings=3"], "evader.settings: expected a mapping, got 3"),
])
def test_cli_strategy_settings_are_validated_against_the_chosen_strategy(capsys, args, expected):
    assert _cli_error(capsys, "simulate", "--no-figures", *args).startswith(expected)


def test_cli_strategy_settings_reach_the_chosen_strategy(tmp_path, capsys):
    import json

    from learngame.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "--pursuer", "rhc", "--set", "pursuer.settings.N=4", "--set", "scenario.t_max=0.2",
                 "--no-figures", "--json", "--out", str(out)]) == 0
    capsys.readouterr()
    cfg = json.loads((out / "outcome.json").read_text())["config"]
    assert cfg["pursuer"] == {"strategy": "rhc", "settings": {"N": 4}}
