"""Expert data generation: per-step records from the information sets, chunked writes, resume, CLI."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

import learngame.jobs.generate as gen_mod
from learngame.cli import main as cli_main
from learngame.data.records import load_dataset, load_episodes, read_manifest
from learngame.game.events import Outcome
from learngame.game.info import EVADER_KEYS, PURSUER_KEYS
from learngame.game.scenario import sample_params
from learngame.infra.config import ConfigError
from learngame.jobs.generate import generate, load_generate_config
from learngame.policies.features import evader_features, feature_dim, pursuer_features
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.fixtures.cheap_generate import CHEAP, CONFIG, assert_same, cheap_config  # noqa: E402


def test_default_config_loads_and_names_experts():
    cfg = load_generate_config(CONFIG)
    assert cfg.game.pursuer.strategy == "rhc" and cfg.game.evader.strategy == "rhc"
    assert cfg.game.distribution is not None and cfg.episodes >= 1
    dec = load_generate_config(CONFIG.with_name("generate_deceptive.yaml"))
    assert dec.game.evader.strategy == "deceptive" and dec.episodes == cfg.episodes
    with pytest.raises(ConfigError, match="batch_size: must be >= 1"):
        load_generate_config(CONFIG, ["batch_size=0"])
    with pytest.raises(ConfigError, match="game.scenario.nope: unknown key"):
        load_generate_config(CONFIG, ["game.scenario.nope=1"])


def test_records_come_from_information_sets_and_match_simulate(tmp_path):
    cfg = cheap_config(tmp_path / "ds")
    root = generate(cfg)
    data = load_dataset(root, require_complete=True)
    eps = load_episodes(root, require_complete=True)
    man = read_manifest(root)
    assert man["n_chunks"] == 3 and sorted(p.name for p in (root / "chunks").iterdir()) == [
        "chunk_000000", "chunk_000001", "chunk_000002"]
    assert eps.batch_size[0] == 7 and torch.equal(eps["episode"], torch.arange(7))
    assert data.batch_size[0] == int(eps["steps"].sum())
    # information sets hold exactly the player's keys; the pursuer's has no true rho / obstacle
    assert set(data["pursuer", "info"].keys()) == set(PURSUER_KEYS)
    assert set(data["evader", "info"].keys()) == set(EVADER_KEYS)
    assert data["pursuer", "obs"].shape == (data.batch_size[0], feature_dim("pursuer"))
    assert data["pursuer", "obs"].dtype == torch.float32
    torch.testing.assert_close(data["pursuer", "obs"], pursuer_features(data["pursuer", "info"]).float())
    torch.testing.assert_close(data["evader", "obs"], evader_features(data["evader", "info"]).float())
    # stored actions are the experts' actions on the stored info sets
    torch.testing.assert_close(data["pursuer", "action"], PurePursuit()(data["pursuer", "info"]))
    torch.testing.assert_close(data["evader", "action"], Flee()(data["evader", "info"]))
    torch.testing.assert_close(torch.linalg.vector_norm(data["pursuer", "heading"], dim=-1),
                               torch.ones(data.batch_size[0], dtype=torch.float64))
    # every row is a decision of a running game; the info set is the referee state
    assert bool((data["state", "outcome"] == Outcome.running).all())
    torch.testing.assert_close(data["pursuer", "info", "x_p"], data["state", "x_p"])
    torch.testing.assert_close(data["evader", "info", "rho"], data["params", "rho"])
    # consecutive rows of an episode follow the dynamics x^{k+1} = x^k + u dt
    same = data["episode"][1:] == data["episode"][:-1]
    dt = data["params", "dt"][:-1, None]
    torch.testing.assert_close(data["state", "x_p"][1:][same], (data["state", "x_p"][:-1] + data["pursuer", "action"][:-1] * dt)[same])
    assert bool((data["step"][1:][same] == data["step"][:-1][same] + 1).all())
    # an independent replay with simulate() on the same scenarios gives the same outcomes and lengths
    for i, (e0, e1) in enumerate(((0, 3), (3, 6), (6, 7))):
        g = torch.Generator().manual_seed(gen_mod.chunk_seed(cfg.resolved_seed, i))
        params = sample_params(cfg.game.distribution, cfg.game.scenario, e1 - e0, g)
        assert_same(params, eps["params"][e0:e1])
        final = simulate(params, PurePursuit(), Flee())[:, -1]
        assert torch.equal(final["outcome"], eps["outcome"][e0:e1])
        assert torch.equal(final["step"], eps["steps"][e0:e1])
        rows = (data["episode"] >= e0) & (data["episode"] < e1)
        assert torch.equal(data["outcome"][rows], eps["outcome"][data["episode"][rows]])
    summary = json.loads((root / "summary.json").read_text())
    assert summary["complete"] and summary["episodes"] == 7 and summary["steps"] == data.batch_size[0]
    assert sum(summary["outcomes"].values()) == 7


def test_resume_after_interruption_gives_the_uninterrupted_dataset(tmp_path, monkeypatch):
    full = load_dataset(generate(cheap_config(tmp_path / "full")))
    # 1) stop cleanly after one chunk, 2) crash in the middle of the next one, 3) resume
    part = cheap_config(tmp_path / "part")
    generate(part, max_chunks=1)
    assert gen_mod.completed_chunks(part.out) == [0]
    with pytest.raises(ValueError, match="incomplete"):
        load_dataset(part.out, require_complete=True)
    calls = {"n": 0}
    real_write = gen_mod._write_chunk

    def dying_write(root, i, steps, episodes, meta):
        calls["n"] += 1
        tmp = Path(root) / "chunks" / f"{gen_mod.TMP_PREFIX}{i:06d}"
        tmp.mkdir(parents=True)
        steps[: steps.batch_size[0] // 2].memmap(prefix=tmp / "steps")  # half-written chunk, then the kill
        raise KeyboardInterrupt

    monkeypatch.setattr(gen_mod, "_write_chunk", dying_write)
    with pytest.raises(KeyboardInterrupt):
        generate(part, resume=True)
    assert calls["n"] == 1 and gen_mod.completed_chunks(part.out) == [0]
    assert (Path(part.out) / "chunks" / f"{gen_mod.TMP_PREFIX}000001").is_dir()
    monkeypatch.setattr(gen_mod, "_write_chunk", real_write)
    with pytest.raises(ValueError, match="already holds a dataset; pass --resume"):
        generate(part)
    with pytest.raises(ConfigError, match="episodes: differs from the dataset on disk"):
        generate(cheap_config(tmp_path / "part", "episodes=9"), resume=True)
    generate(part, resume=True)
    assert gen_mod.completed_chunks(part.out) == [0, 1, 2]
    assert not any(p.name.startswith(gen_mod.TMP_PREFIX) for p in (Path(part.out) / "chunks").iterdir())
    assert_same(load_dataset(part.out, require_complete=True), full)
    # a different seed gives a different dataset (the comparison above can fail)
    other = load_dataset(generate(cheap_config(tmp_path / "seed1", "seed=1")))
    assert other.batch_size != full.batch_size or not torch.equal(other["params", "x_e0"], full["params", "x_e0"])


def test_cli_generate(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["generate", "--config", str(CONFIG), "--out", str(out), "--no-progress"]
    for s in CHEAP[:-3] + ["episodes=4", "batch_size=2"]:
        args += ["--set", s]
    assert cli_main(args + ["--max-chunks", "1"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["chunks_done"] == 1 and not first["complete"]
    assert cli_main(args) == 2  # existing dataset without --resume: one-line error
    assert "already holds a dataset" in capsys.readouterr().err
    assert cli_main(args + ["--resume"]) == 0
    done = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert done["complete"] and done["episodes"] == 4 and done["out"] == str(out)
    bad = tmp_path / "bad"
    assert cli_main(["generate", "--config", str(CONFIG), "--set", "game.pursuer.strategy=pure_pursuit",
                     "--set", "game.evader.strategy=nope", "--out", str(bad), "--no-progress"]) == 2
    assert "evader.strategy: unknown strategy 'nope'" in capsys.readouterr().err
    assert not bad.exists()  # a bad spec fails before anything is written


def test_game_config_file_is_resolved_next_to_the_yaml_and_overridable(tmp_path):
    sub = tmp_path / "cfgs"
    sub.mkdir()
    (sub / "game.yaml").write_text("scenario: {t_max: 3.0, v_c: 0.5}\npursuer: {strategy: pure_pursuit}\n"
                                   "evader: {strategy: flee}\ndistribution: {}\n")
    (sub / "gen.yaml").write_text("game_config: game.yaml\nepisodes: 2\ngame:\n  scenario: {v_c: 0.4}\n")
    cfg = load_generate_config(sub / "gen.yaml", ["game.scenario.t_max=2.0"])
    assert cfg.game_config == str((sub / "game.yaml").resolve())
    assert cfg.game.scenario.v_c == 0.4  # the generate file beats the game file
    assert cfg.game.scenario.t_max == 2.0  # and overrides beat both
    assert cfg.game.pursuer.strategy == "pure_pursuit" and cfg.game.distribution is not None
    with pytest.raises(ConfigError, match="missing.yaml: config file not found"):
        load_generate_config(sub / "gen.yaml", ["game_config=missing.yaml"])


class _PlanningPursuer(PurePursuit):
    """Pure pursuit that also reports a 3-step straight-line plan and a key clashing with a reserved name."""

    def act(self, info):
        out = super().act(info)
        k = torch.arange(1.0, 4.0, dtype=torch.float64)[:, None]
        out["lookahead"] = info["x_p"].unsqueeze(1) + (out["action"] * info["dt"][:, None]).unsqueeze(1) * k
        out["obs"] = torch.ones(info.batch_size[0])
        return out


def test_rollout_chunk_stores_expert_extras(tmp_path):
    cfg = cheap_config(tmp_path / "unused")
    params = sample_params(cfg.game.distribution, cfg.game.scenario, 3, torch.Generator().manual_seed(5))
    steps, episodes = gen_mod.rollout_chunk(params, _PlanningPursuer(), Flee(), record_extras=True)
    assert steps["pursuer", "lookahead"].shape == (steps.batch_size[0], 3, 2)
    torch.testing.assert_close(steps["pursuer", "lookahead"][:, 0],
                               steps["state", "x_p"] + steps["pursuer", "action"] * steps["params", "dt"][:, None])
    assert torch.equal(steps["pursuer", "expert_obs"], torch.ones(steps.batch_size[0]))
    assert steps["pursuer", "obs"].shape[-1] == feature_dim("pursuer")  # the features are not overwritten
    bare, _ = gen_mod.rollout_chunk(params, _PlanningPursuer(), Flee(), record_extras=False)
    assert set(bare["pursuer"].keys()) == {"obs", "info", "action", "heading"}
    assert torch.equal(bare["pursuer", "action"], steps["pursuer", "action"])
    assert episodes.batch_size[0] == 3 and int(episodes["steps"].sum()) == steps.batch_size[0]


def test_shards_fill_one_dataset_equal_to_a_single_process_run(tmp_path):
    full = load_dataset(generate(cheap_config(tmp_path / "full")))
    shared = cheap_config(tmp_path / "shared")
    generate(shared, shard=(1, 2))  # writes the manifest and chunk 1
    assert gen_mod.completed_chunks(shared.out) == [1]
    generate(shared, resume=True, shard=(0, 2))
    assert gen_mod.completed_chunks(shared.out) == [0, 1, 2]
    assert_same(load_dataset(shared.out, require_complete=True), full)
    with pytest.raises(ValueError, match="shard"):
        generate(shared, resume=True, shard=(2, 2))
