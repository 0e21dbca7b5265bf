"""Training runs log scalars through torchrl's logger interface, chosen in the config (CSV by default)."""

from __future__ import annotations

import importlib.util

import pytest

from learngame.infra.config import ConfigError
from learngame.training.bookkeeping import LOGGERS, TrainingRun, make_logger, validate_logger


def _run(tmp_path, name="run"):
    return TrainingRun("t", {"a": 1}, out=tmp_path / name, seed=0)


def test_csv_logger_is_the_default_and_writes_scalars(tmp_path):
    from learngame.jobs.distill import DistillConfig
    from learngame.jobs.finetune import FinetuneConfig

    assert DistillConfig().logger == "csv" and FinetuneConfig().logger == "csv"
    run = _run(tmp_path)
    logger = make_logger("csv", "exp", run)
    for step in range(3):
        logger.log_scalar("round/loss", 0.5 * step, step=step)
    files = list((run.root / "logs").rglob("*.csv"))
    assert files, list((run.root / "logs").rglob("*"))
    text = files[0].read_text()
    assert "1.0" in text and len(text.strip().splitlines()) >= 3


@pytest.mark.skipif(importlib.util.find_spec("tensorboard") is None, reason="tensorboard not installed")
def test_tensorboard_logger_and_legacy_switch(tmp_path):
    run = _run(tmp_path)
    logger = make_logger("csv", "exp", run, tensorboard=True)  # the legacy tensorboard: true
    assert type(logger).__name__ == "TensorboardLogger"
    logger.log_scalar("x", 1.0, step=0)
    logger.experiment.flush()
    assert list((run.root / "tensorboard").rglob("events.out.tfevents*"))
    assert type(make_logger(True, "exp", _run(tmp_path, "b"))).__name__ == "TensorboardLogger"


def test_logger_choice_is_validated(tmp_path):
    from learngame.jobs.distill import DistillConfig

    assert make_logger("none", "exp", _run(tmp_path)) is None
    assert "mlflow" in LOGGERS
    with pytest.raises(ConfigError, match="logger: unknown logger 'bogus'"):
        validate_logger("bogus")
    with pytest.raises(ConfigError, match="^logger: unknown"):
        DistillConfig(logger="bogus").validate()
    if importlib.util.find_spec("mlflow") is None:
        with pytest.raises(ConfigError, match="^logger: mlflow needs the mlflow package"):
            make_logger("mlflow", "exp", _run(tmp_path, "c"))
