"""The installable package: a wheel built from the sources, installed into a fresh venv, runs the README's main
job, ``evaluate --quick`` and ``export`` + ONNX Runtime from a folder that has no configs/ or checkpoints/.

The fresh venv reuses this environment's installed dependencies through a ``.pth`` line (nothing is
downloaded); ``pip install --no-index learngame[deploy,marl]`` still resolves every declared dependency
against them, so a missing or wrong requirement fails here. The numba kernels' on-disk cache of the source
tree is copied next to the installed sources (same bytes, same mtimes): otherwise the installed copy compiles
the experts from scratch (minutes on two cores), which tests numba, not the package.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "learngame", "configs", "checkpoints")


def test_pyproject_lists_every_package():
    """The explicit package list (needed for the data packages' mapping) names every package folder."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "learngame").rglob("__init__.py")
             if "__pycache__" not in p.parts}
    assert found <= listed, f"add to [tool.setuptools] packages: {sorted(found - listed)}"


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: int = 600) -> subprocess.CompletedProcess:
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stdout[-2000:]}\n{res.stderr[-3000:]}"
    return res


def _warm_numba_cache(installed: Path) -> None:
    """Copy the source tree's numba cache files beside the installed, byte-identical sources (numba keys a
    cache on the source file's mtime and size, so the installed copies get the sources' mtimes)."""
    import learngame.experts.numba_backend.games  # noqa: F401 - compiles (or loads) the source tree's cache
    import learngame.policies.fast  # noqa: F401

    for py in sorted((ROOT / "learngame").rglob("*.py")):
        dst = installed / py.relative_to(ROOT / "learngame")
        if dst.is_file() and dst.read_bytes() == py.read_bytes():  # every source: the stale-cache guard compares
            st = py.stat()  # a cache with the mtimes of the sources it inlines (experts/spec.py), not only its own
            os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))
    for cache in sorted((ROOT / "learngame").rglob("__pycache__")):
        dst = installed / cache.parent.relative_to(ROOT / "learngame")
        if dst.is_dir() and any(cache.glob("*.nbi")):
            (dst / "__pycache__").mkdir(exist_ok=True)
            for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
                shutil.copy2(f, dst / "__pycache__" / f.name)


def test_wheel_installs_and_runs_from_another_folder(tmp_path):
    pytest.importorskip("onnxruntime")
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
        else:
            shutil.copy2(p, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["OMP_NUM_THREADS"] = "1"
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(dist), str(src)],
         tmp_path, env)
    wheel = next(dist.glob("learngame-*.whl"))

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    py = venv / "bin" / "python"
    purelib = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        tmp_path, env).stdout.strip())
    (purelib / "_learngame_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-index", "-q",
          f"learngame[deploy,marl] @ {wheel.as_uri()}"], tmp_path, env)
    installed = purelib / "learngame"
    assert (installed / "_data" / "configs" / "paper" / "DOC_colli.yaml").is_file()
    assert (installed / "_data" / "checkpoints" / "pursuer_risk_finetuned.pt").is_file()
    _warm_numba_cache(installed)

    work = tmp_path / "elsewhere"
    work.mkdir()
    cli = str(venv / "bin" / "learngame")
    where = _run([str(py), "-c", "import learngame; print(learngame.__file__)"], work, env).stdout.strip()
    assert Path(where).is_relative_to(purelib), where  # the wheel's copy, not the source tree

    listing = json.loads(_run([cli, "configs", "--json"], work, env).stdout)
    assert "paper/DOC_colli" in listing["configs"] and "eval/quick" in listing["configs"]
    assert Path(listing["checkpoints"]["pursuer_risk_finetuned"]).is_relative_to(installed)

    # the README's main job, then the same job from the source tree: identical results
    _run([cli, "reproduce-paper", "--cases", "DOC_colli,Decept_colli", "--out", "qs", "--no-progress"], work, env)
    mine = json.loads((work / "qs" / "metrics.json").read_text())
    ref_env = dict(env, PYTHONPATH=str(ROOT))
    _run([sys.executable, "-m", "learngame.cli", "reproduce-paper", "--cases", "DOC_colli,Decept_colli", "--out",
          str(tmp_path / "ref"), "--no-progress"], tmp_path, ref_env)
    ref = json.loads((tmp_path / "ref" / "metrics.json").read_text())

    def numbers(rows):  # everything but wall-clock times and file locations
        return [{k: v for k, v in r.items() if not k.startswith("wall_ms") and k != "figure"} for r in rows]

    assert [r["case"] for r in mine] == ["DOC_colli", "Decept_colli"]
    assert json.dumps(numbers(mine), sort_keys=True) == json.dumps(numbers(ref), sort_keys=True)
    assert (work / "qs" / "table.md").is_file()

    # the evaluation harness's quick suite (shipped config, shipped checkpoints) and a named config
    _run([cli, "evaluate", "--quick", "--out", "evq", "--no-progress"], work, env)
    assert (work / "evq" / "report.md").is_file()
    named = ("from learngame.game.config import load_game_config; from learngame.strategies import make_strategy\n"
             "cfg = load_game_config('paper/DOC_colli'); s = make_strategy('pursuer', 'checkpoint:pursuer_risk_finetuned')\n"
             "print(cfg.pursuer.strategy, s.header['player'])")
    assert _run([str(py), "-c", named], work, env).stdout.split() == ["rhc", "pursuer"]

    # learngame[deploy]: export a shipped checkpoint to ONNX and run it with ONNX Runtime, without learngame
    out = json.loads(_run([cli, "export", "evader_eo_dagger", "--format", "onnx", "--out", "e.onnx", "--json",
                           "--check-states", "32"], work, env).stdout.strip().splitlines()[-1])
    assert out["max_abs_diff_vs_act"] <= 2e-5
    code = ("import sys, numpy as np, onnxruntime as ort\n"
            "sys.modules['learngame'] = None\n"
            "s = ort.InferenceSession('e.onnx', providers=['CPUExecutionProvider'])\n"
            "meta = s.get_modelmeta().custom_metadata_map\n"
            "x = np.zeros((2, 16)); x[:, 2] = 3.0; x[:, 4] = 1.5; x[:, 8] = 1.0; x[:, 9:14] = [1, .8, .1, .5, .1]\n"
            "h = s.run(['heading'], {'info': x})[0]\n"
            "print(meta['player'], h.shape, float(np.abs(np.linalg.norm(h, axis=1) - 1).max()))\n")
    res = _run([str(py), "-c", code], work, env)
    player, *_, err = res.stdout.split()
    assert player == "evader" and float(err) < 1e-6
