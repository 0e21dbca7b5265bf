"""The true obstacle velocity ``rho``, drawn around the nominal ``rho_bar`` that the pursuer knows (Sec. 2).

The one sampler of true obstacles: fine-tuning draws its training and held-out games with it, and the
evaluation harness its Monte Carlo draws (:class:`learngame.evaluation.config.MonteCarloConfig` extends
:class:`TrueRhoConfig`). Only the referee and the evader read the draw; the pursuer's information set never
holds ``rho``. :func:`sample_true_rho` replaces ``params["rho"]`` of a batch of scenarios; ``rho_bar`` and
everything else stay as they are, so the same scenarios can be replayed against other draws.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.sensitivity import cartesian_to_polar, polar_to_cartesian
from learngame.infra.config import ConfigError

KINDS = ("disc", "gaussian", "model", "polar_gaussian")


@dataclass
class TrueRhoConfig:
    """The uncertainty distribution of the true obstacle velocity around ``rho_bar``."""

    kind: str = "disc"
    """``disc``: ``rho = rho_bar + r [cos a, sin a]``, ``r`` uniform in ``radius``, ``a`` uniform (the
    distillation data's ``distribution.rho_dev``); ``gaussian``: ``rho_bar + sigma N(0, I)`` (Cartesian);
    ``model``: Gaussian along the parameters the pursuer's model marks uncertain (``diag Q > 0``: Cartesian
    components with ``sigma``, polar speed with ``sigma_speed``, heading with ``sigma_heading_deg``; every
    parameter of his parametrisation when his ``Q = 0``); ``polar_gaussian``: speed and heading of
    ``rho_bar`` perturbed by normal draws with ``sigma_speed`` and ``sigma_heading_deg`` (speed clamped at 0)."""
    radius: tuple[float, float] = (0.0, 0.15)
    """``disc``: range of ``|rho - rho_bar|``."""
    sigma: float = 0.08
    """``gaussian`` / ``model`` (Cartesian): standard deviation of each component."""
    sigma_speed: float = 0.08
    """``model`` (polar): standard deviation of the speed."""
    sigma_heading_deg: float = 20.0
    """``model`` (polar): standard deviation of the heading, degrees."""

    def validate(self, prefix: str = "true_rho") -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"{prefix}.kind: must be one of {list(KINDS)}, got {self.kind!r}")
        lo, hi = self.radius
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise ConfigError(f"{prefix}.radius: needs 0 <= low <= high (finite), got {list(self.radius)}")
        for n in ("sigma", "sigma_speed", "sigma_heading_deg"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{prefix}.{n}: must be a finite number >= 0, got {v!r}")


def sample_true_rho(params: TensorDict, cfg: TrueRhoConfig, generator: torch.Generator | None = None) -> Tensor:
    """Draws of the true ``rho [B, 2]`` around ``params["rho_bar"]`` (on the generator's device, then moved)."""
    rho_bar = params["rho_bar"]
    B = rho_bar.shape[0]
    dev = generator.device if generator is not None else torch.device("cpu")
    kw = dict(dtype=rho_bar.dtype, device=dev)
    bar = rho_bar.to(dev)
    if cfg.kind == "disc":
        lo, hi = cfg.radius
        r = lo + (hi - lo) * torch.rand(B, generator=generator, **kw)
        a = 2 * math.pi * torch.rand(B, generator=generator, **kw)
        rho = bar + r.unsqueeze(-1) * torch.stack([a.cos(), a.sin()], -1)
    elif cfg.kind == "gaussian":
        rho = bar + cfg.sigma * torch.randn(B, 2, generator=generator, **kw)
    elif cfg.kind == "polar_gaussian":
        speed = torch.linalg.vector_norm(bar, dim=-1) + cfg.sigma_speed * torch.randn(B, generator=generator, **kw)
        head = torch.atan2(bar[..., 1], bar[..., 0]) + math.radians(cfg.sigma_heading_deg) * torch.randn(
            B, generator=generator, **kw)
        speed = speed.clamp_min(0.0)
        rho = torch.stack([speed * head.cos(), speed * head.sin()], -1)
    else:
        z = torch.randn(B, 2, generator=generator, **kw)
        diag = params["Q"].to(dev).diagonal(dim1=-2, dim2=-1)
        mask = (diag > 0).to(bar.dtype)
        mask = torch.where(mask.sum(-1, keepdim=True) > 0, mask, torch.ones_like(mask))  # Q = 0: all uncertain
        polar = params["polar"].to(dev)
        cart = bar + cfg.sigma * z * mask
        pol = cartesian_to_polar(bar)
        std = torch.tensor([cfg.sigma_speed, math.radians(cfg.sigma_heading_deg)], **kw)
        pol = pol + std * z * mask
        rho = torch.where(polar.unsqueeze(-1), polar_to_cartesian(pol[..., 0].abs(), pol[..., 1]), cart)
    return rho.to(rho_bar.device)


def with_true_rho(params: TensorDict, cfg: TrueRhoConfig, generator: torch.Generator | None = None) -> TensorDict:
    """A copy of ``params`` whose ``rho`` is drawn by :func:`sample_true_rho`."""
    out = params.clone()
    out["rho"] = sample_true_rho(params, cfg, generator)
    return out
