"""Scenario parameters as batched tensors: from a :class:`ScenarioConfig` or sampled from a distribution.

The params TensorDict (``batch_size=[B]``) is what environments, experts and the referee read:
``u_c, v_c, eps, r_o, dt, t_max [B]``; ``x_p0, x_e0, x_w0, rho_bar, rho [B, 2]``; ``Q [B, 2, 2]`` over
the Cartesian ``(rho_1, rho_2)`` or polar ``(speed, heading)`` parameters; ``polar [B]`` (bool).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from learngame.game.config import CARTESIAN, POLAR, DistributionConfig, ScenarioConfig

SCALAR_KEYS = ("u_c", "v_c", "eps", "r_o", "dt", "t_max")
VECTOR_KEYS = ("x_p0", "x_e0", "x_w0", "rho_bar", "rho")


def dtype_of(name: str) -> torch.dtype:
    return {"float32": torch.float32, "float64": torch.float64}[name]


def scenario_params(
    cfg: ScenarioConfig, batch_size: int = 1, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float64
) -> TensorDict:
    """The same scenario repeated ``batch_size`` times."""
    B = batch_size
    kw = dict(dtype=dtype, device=device)
    data = {k: torch.full((B,), float(getattr(cfg, k)), **kw) for k in SCALAR_KEYS}
    data["x_p0"] = torch.tensor(cfg.x_p0, **kw).expand(B, 2).clone()
    data["x_e0"] = torch.tensor(cfg.x_e0, **kw).expand(B, 2).clone()
    data["x_w0"] = torch.tensor(cfg.x_w0, **kw).expand(B, 2).clone()
    data["rho_bar"] = torch.tensor(cfg.rho_bar.cartesian(), **kw).expand(B, 2).clone()
    data["rho"] = torch.tensor(cfg.rho.cartesian(), **kw).expand(B, 2).clone()
    data["Q"] = torch.tensor(cfg.Q_matrix(), **kw).expand(B, 2, 2).clone()
    data["polar"] = torch.full((B,), cfg.polar, dtype=torch.bool, device=device)
    return TensorDict(data, batch_size=[B], device=device)


def _uniform(lo, hi, shape, gen, **kw) -> torch.Tensor:
    lo = torch.as_tensor(lo, **kw)
    hi = torch.as_tensor(hi, **kw)
    return lo + (hi - lo) * torch.rand(shape, generator=gen, **kw)


def sample_params(
    dist: DistributionConfig,
    base: ScenarioConfig,
    batch_size: int,
    generator: torch.Generator | None = None,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float64,
) -> TensorDict:
    """Draw ``batch_size`` scenarios; players are resampled until they start clear of the obstacle.

    Sampling happens on the generator's device (CPU by default) and is moved to ``device`` at the end,
    so the same seed gives the same scenarios on every device.
    """
    gen_dev = generator.device if generator is not None else torch.device("cpu")
    kw = dict(dtype=dtype, device=gen_dev)
    B = batch_size
    p = scenario_params(base, B, gen_dev, dtype)
    x_w0 = _uniform(dist.x_w0.low, dist.x_w0.high, (B, 2), generator, **kw)
    r_o = p["r_o"]
    x_p0 = torch.empty(B, 2, **kw)
    x_e0 = torch.empty(B, 2, **kw)
    todo = torch.ones(B, dtype=torch.bool, device=gen_dev)
    for _ in range(1000):  # rejection sampling, vectorised over the batch
        cand_p = _uniform(dist.x_p0.low, dist.x_p0.high, (B, 2), generator, **kw)
        cand_e = _uniform(dist.x_e0.low, dist.x_e0.high, (B, 2), generator, **kw)
        ok = (
            (torch.linalg.vector_norm(cand_p - x_w0, dim=-1) > r_o + dist.min_separation)
            & (torch.linalg.vector_norm(cand_e - x_w0, dim=-1) > r_o + dist.min_separation)
            & (torch.linalg.vector_norm(cand_p - cand_e, dim=-1) > p["eps"] + dist.min_separation)
        )
        take = todo & ok
        x_p0 = torch.where(take.unsqueeze(-1), cand_p, x_p0)
        x_e0 = torch.where(take.unsqueeze(-1), cand_e, x_e0)
        todo = todo & ~ok
        if not bool(todo.any()):
            break
    else:
        raise ValueError("distribution: could not place players clear of the obstacle; widen the start boxes")
    speed = _uniform(*dist.rho_bar_speed, (B,), generator, **kw)
    heading = torch.deg2rad(_uniform(*dist.rho_bar_heading_deg, (B,), generator, **kw))
    rho_bar = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], -1)
    dev_mag = _uniform(*dist.rho_dev, (B,), generator, **kw)
    dev_dir = _uniform(0.0, 2 * math.pi, (B,), generator, **kw)
    rho = rho_bar + dev_mag.unsqueeze(-1) * torch.stack([torch.cos(dev_dir), torch.sin(dev_dir)], -1)
    model_idx = torch.randint(len(dist.uncertainty_models), (B,), generator=generator, device=gen_dev)
    masks = torch.tensor(
        [[float(n in m) for n in (POLAR if m[0] in POLAR else CARTESIAN)] for m in dist.uncertainty_models], **kw
    )
    polar_of_model = torch.tensor([m[0] in POLAR for m in dist.uncertainty_models], device=gen_dev)
    q = _uniform(*dist.Q, (B,), generator, **kw)
    q = torch.where(torch.rand(B, generator=generator, **kw) < dist.Q_zero_prob, torch.zeros_like(q), q)
    mask = masks[model_idx]
    p.update(
        {
            "x_p0": x_p0,
            "x_e0": x_e0,
            "x_w0": x_w0,
            "rho_bar": rho_bar,
            "rho": rho,
            "Q": q[:, None, None] * torch.diag_embed(mask),
            "polar": polar_of_model[model_idx],
        }
    )
    return p.to(device)
