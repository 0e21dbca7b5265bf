"""The paper's eight simulations (Sec. 5, Figs. DOC_colli ... Desensi_Decept_LM): the case table and its configs.

Each case names its config under ``configs/paper/``, the outcome the paper states for it and the snapshot
times of its figure caption. Outcomes use the referee's names everywhere, as ``simulate`` does
(:data:`learngame.game.events.EVENTS`): ``capture``, ``pursuer_collision``, ``evader_collision``,
``timeout``. The paper's own wording maps onto them in one place, :data:`PAPER_WORDING`: "collides with the
obstacle" is ``pursuer_collision`` (the pursuer strictly inside the TRUE obstacle first), "stuck in a local
minimum" is ``timeout`` (``t_max`` reached with neither a capture nor a collision).

Stdlib, PyYAML and the game's schemas only (no torch): the CLI checks ``--cases`` and the evaluation suites
check ``paper_cases`` against :data:`CASE_NAMES` before anything heavy is imported.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from learngame.game.config import GameConfig, load_game_config
from learngame.infra.config import ConfigError
from learngame.infra.resources import data_dir

CONFIG_DIR = data_dir("configs") / "paper"
"""Where the eight case files live (``configs/paper`` at the repository root, or in the installed package)."""

PAPER_WORDING = {
    "capture": "captures the evader",
    "pursuer_collision": "collides with the obstacle",
    "evader_collision": "the evader collides (never stated in the paper)",
    "timeout": "stuck in a local minimum",
}
"""How the paper words each referee outcome (keys: :data:`learngame.game.events.EVENTS`; Sec. 5 captions); the only
place the two vocabularies meet."""


@dataclass(frozen=True)
class PaperCase:
    """One figure of Sec. 5: its config file, the outcome the paper states and the caption's times."""

    name: str
    """Figure label in the paper, e.g. ``Desensi_NoDecept_2``."""
    config: str
    """File name under :data:`CONFIG_DIR`."""
    paper_outcome: str
    """The outcome the caption states, in the referee's names (see :data:`PAPER_WORDING`)."""
    times: tuple[float, ...]
    """Snapshot times of the figure's sub-panels (empty: the figure shows the end of the game)."""
    games: str
    """Which games the players solve, as :func:`learngame.plotting.scene.game_label` names the case's config."""

    @property
    def path(self) -> Path:
        return CONFIG_DIR / self.config


CASES: tuple[PaperCase, ...] = (
    PaperCase("DOC_colli", "DOC_colli.yaml", "pursuer_collision", (), "P_o vs E_o"),
    PaperCase("Desensi_NoDecept_1", "Desensi_NoDecept_1.yaml", "capture", (0.4, 2.8, 5.7), "P_r (Q=1, rho_2) vs E_o"),
    PaperCase("Desensi_NoDecept_2", "Desensi_NoDecept_2.yaml", "capture", (1.0, 3.0, 5.6), "P_r (Q=1, rho_1) vs E_o"),
    PaperCase("Desensi_NoDecept_3", "Desensi_NoDecept_3.yaml", "capture", (2.4, 3.2, 6.4), "P_r (Q=1, rho_1) vs E_o"),
    PaperCase("Desensi_heading", "Desensi_heading.yaml", "capture", (1.2, 2.3, 10.0), "P_r (Q=2.5, heading) vs E_o"),
    PaperCase("Decept_colli", "Decept_colli.yaml", "pursuer_collision", (0.6, 1.7, 2.6), "P_o vs E_d"),
    PaperCase("Desensi_Decept", "Desensi_Decept.yaml", "capture", (1.3, 3.8, 8.4), "P_r (Q=0.5, rho_1, rho_2) vs E_d"),
    PaperCase("Desensi_Decept_LM", "Desensi_Decept_LM.yaml", "timeout", (1.2, 2.3, 10.0), "P_r (Q=0.5, rho_2) vs E_d"),
)
CASE_NAMES = tuple(c.name for c in CASES)


def get_case(name: str) -> PaperCase:
    for c in CASES:
        if c.name == name:
            return c
    raise ConfigError(f"--cases: unknown case {name!r}; choose from {', '.join(CASE_NAMES)}")


def select_cases(spec: str | Sequence[str] | None) -> list[PaperCase]:
    """Cases from a comma-separated list (``None`` or empty: all eight, in the paper's order)."""
    if not spec:
        return list(CASES)
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    return [get_case(n) for n in names if n]


def load_case_config(case: PaperCase, overrides: Sequence[str] = (), mode: str | None = None) -> GameConfig:
    """The case's :class:`GameConfig` (with ``inherit`` resolved), ``key=value`` overrides and referee mode."""
    ov = list(overrides)
    if mode is not None:
        ov.append(f"scenario.event_mode={mode}")
    return load_game_config(case.path, ov)


def snapshot_times(case: PaperCase, t_end: float, dt: float) -> list[float]:
    """The caption's times, clipped to the end of our game; when the caption has none (Fig. DOC_colli
    shows the end of the game), the last decision (with its look-ahead) and the end."""
    times = [min(t, t_end) for t in case.times] or [max(t_end - dt, 0.0), t_end]
    out: list[float] = []
    for t in times:
        if not out or abs(t - out[-1]) > 1e-9:
            out.append(t)
    return out
