"""The top-level ``trainers/`` entry scripts run their job's CLI (``python trainers/X.py ARGS`` = ``learngame X``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("job, config", [("generate", "generate.yaml"), ("distill", "distill/pursuer.yaml"),
                                         ("finetune", "finetune/tiny.yaml")])
def test_entry_script_is_the_job_cli(job, config, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, str(ROOT / "trainers" / f"{job}.py"), "--config", str(ROOT / "configs" / config),
                          "--set", "bogus_key=1"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "bogus_key" in res.stderr, res.stderr[-2000:]
