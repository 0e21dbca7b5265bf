"""The evaluation suite's typed configuration (``configs/eval/*.yaml``) and strategy-entry specs.

A suite names the strategies of each player (:class:`EntryConfig`), the scenarios every pairing plays
(:class:`ScenarioSetConfig`: paper cases plus sampled ones), the Monte Carlo draws of the true obstacle
velocity (:class:`MonteCarloConfig`), which pairings to play (:class:`BlockConfig`) and which paired
analyses to compute (:class:`ComparisonConfig`, ``deception``, ``information``).

A pursuer entry's ``Q`` / ``uncertainty`` override the scenario's risk weight and uncertainty model for that
entry only: they are part of the pursuer's information set (:mod:`learngame.game.info`), so the RHC expert and a
risk-conditioned learned pursuer both see them, while the true obstacle, the evader and the referee do not
change (paired design). ``informed:<spec>`` builds the named pursuer on a view whose nominal obstacle
velocity IS the true ``rho``: an oracle baseline for the value of information, never reachable from a
normal pursuer's information set.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from learngame.evaluation.shield_report import ShieldConfig
from learngame.evaluation.shield_report import validate as validate_shield
from learngame.game.config import CARTESIAN, POLAR, DistributionConfig, ScenarioConfig, StrategySpec, validate_Q
from learngame.game.info import PLAYERS
from learngame.game.uncertainty import TrueRhoConfig
from learngame.infra.config import ConfigError, load_config
from learngame.infra.resources import data_dir
from learngame.policies.checkpoint import CHECKPOINT
from learngame.policies.checkpoint import resolve_checkpoint as checkpoint_file

INFORMED = "informed:"
SHIELDED = "shielded:"
ENTRY_KEYS = ("name", "Q", "uncertainty")
"""Keys of a ``SPEC@key=value`` option that go to the entry itself (every other key is a strategy setting)."""
CONFIG_DIR = data_dir("configs") / "eval"
"""``configs/eval`` at the repository root (``default.yaml``, ``quick.yaml``, ``full.yaml``)."""


@dataclass
class EntryConfig:
    """One strategy of a player in the suite: a :class:`~learngame.game.config.StrategySpec` (``strategy``,
    ``settings``; :attr:`spec`, :meth:`of`) with a label and, for the pursuer, the risk overrides. The label comes
    first so that ``EntryConfig("P_r", "rhc")`` reads as it did; the spec's two fields keep their YAML keys."""

    name: str | None = None
    """Label in tables and figures (unique per player); default: derived from the spec and its overrides."""
    strategy: str = "rhc"
    """Registry spec (``rhc``, ``deceptive``, ``pure_pursuit``, ``flee``), ``checkpoint:PATH`` or, for the
    pursuer only, ``informed:<spec>`` (the oracle told the true rho)."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Strategy settings (validated by the strategy, e.g. ``{N: 10}`` or ``{alpha_o: 0.5, alpha_d: 0.5}``)."""
    Q: float | list[list[float]] | None = None
    """Pursuer only: risk weight replacing the scenario's (scalar: times the identity on the uncertain
    parameters; a matrix needs ``uncertainty``). ``None``: the scenario's own Q."""
    uncertainty: list[str] | None = None
    """Pursuer only: the parameters he treats as uncertain, replacing the scenario's model (with ``Q``)."""

    @classmethod
    def of(cls, name: str | None, spec: StrategySpec, **kw: Any) -> EntryConfig:
        """The entry ``name`` playing ``spec`` (its settings copied), with ``kw`` (``Q``, ``uncertainty``)."""
        return cls(name, spec.strategy, dict(spec.settings), **kw)

    @property
    def spec(self) -> StrategySpec:
        """The strategy and its settings as the one shape every config uses."""
        return StrategySpec(self.strategy, dict(self.settings))

    @property
    def informed(self) -> bool:
        return self.strategy.startswith(INFORMED)

    @property
    def base_strategy(self) -> str:
        return self.strategy[len(INFORMED):] if self.informed else self.strategy

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        base = self.strategy
        head, sep, path = base.partition("checkpoint:")
        if sep and set(head.split(":")[:-1]) <= {"informed", "shielded"}:  # [informed:][shielded:]checkpoint:PATH
            base = head + "ckpt:" + Path(path).stem
        opts = [f"{k}={_short(v)}" for k, v in self.settings.items()]
        if self.Q is not None:
            opts.append(f"Q={_short(self.Q)}")
        if self.uncertainty is not None:
            opts.append("unc=" + "+".join(self.uncertainty))
        return base + (f"({', '.join(opts)})" if opts else "")

    def validate(self, player: str, key: str) -> None:
        if not isinstance(self.strategy, str) or not self.strategy:
            raise ConfigError(f"{key}.strategy: expected a strategy spec, got {self.strategy!r}")
        if player == "evader":
            for name in ("Q", "uncertainty"):
                if getattr(self, name) is not None:
                    raise ConfigError(f"{key}.{name}: only a pursuer entry has a risk weight / uncertainty model")
            if self.informed:
                raise ConfigError(f"{key}.strategy: 'informed:' is a pursuer oracle (the evader knows rho already)")
        if self.informed and self.base_strategy.startswith(INFORMED):
            raise ConfigError(f"{key}.strategy: 'informed:' given twice")
        from learngame.strategies.registry import reads_belief

        if not reads_belief(player, self.base_strategy):
            what = [w for w, on in (("'informed:'", self.informed), ("Q", self.Q is not None),
                                    ("uncertainty", self.uncertainty is not None)) if on]
            if what:
                raise ConfigError(f"{key}: {self.base_strategy} ignores the risk weight, the uncertainty model and "
                                  f"rho_bar, so {' and '.join(what)} would change nothing; drop it")
        if self.uncertainty is not None:
            unc = list(self.uncertainty)
            if not unc or len(set(unc)) != len(unc) or not (set(unc) <= set(CARTESIAN) or set(unc) <= set(POLAR)):
                raise ConfigError(f"{key}.uncertainty: distinct names from {list(CARTESIAN)} or {list(POLAR)}, got {unc}")
        if self.Q is not None:
            if isinstance(self.Q, list) and self.uncertainty is None:
                raise ConfigError(f"{key}.Q: a matrix Q needs {key}.uncertainty (its rows' parameters)")
            validate_Q(self.Q, len(self.uncertainty) if self.uncertainty else 1, f"{key}.Q")


def _short(v: Any) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v).replace(" ", "")


@dataclass
class ScenarioSetConfig:
    """The scenarios every pairing plays: the paper's cases and scenarios sampled with the suite's seed."""

    paper_cases: list[str] = field(default_factory=lambda: [
        "DOC_colli", "Desensi_NoDecept_1", "Desensi_NoDecept_2", "Desensi_NoDecept_3", "Desensi_heading",
        "Decept_colli", "Desensi_Decept", "Desensi_Decept_LM",
    ])
    """Paper cases (``configs/paper``) whose scenarios are included (the cases' players are not used)."""
    paper_overrides: dict[str, Any] = field(default_factory=lambda: {"dt": 0.1})
    """Scenario fields set in every paper case. ``dt: 0.1`` by default: two cases use 0.2 in the paper, and the
    shipped policies were trained at 0.1 only (``dt`` is one of their inputs)."""
    sampled: int = 24
    """Scenarios drawn from ``distribution`` (positions, obstacle velocity, uncertainty model and Q)."""
    scenario: ScenarioConfig = field(default_factory=lambda: ScenarioConfig(t_max=12.0))
    """Base of the sampled scenarios (speeds, radii, dt, t_max, relevance)."""
    distribution: DistributionConfig = field(default_factory=DistributionConfig)
    """Distribution of the sampled scenarios (default: the shipped policies' training distribution)."""

    def validate(self, prefix: str = "scenarios") -> None:
        from learngame.paper.cases import CASE_NAMES

        for i, name in enumerate(self.paper_cases):
            if name not in CASE_NAMES:
                raise ConfigError(f"{prefix}.paper_cases[{i}]: unknown case {name!r}; choose from {', '.join(CASE_NAMES)}")
        if isinstance(self.sampled, bool) or not isinstance(self.sampled, int) or self.sampled < 0:
            raise ConfigError(f"{prefix}.sampled: must be an integer >= 0, got {self.sampled!r}")
        if not self.paper_cases and self.sampled == 0:
            raise ConfigError(f"{prefix}: no scenarios (no paper_cases and sampled = 0)")
        known = {f.name for f in ScenarioConfig.__dataclass_fields__.values()}
        for k in self.paper_overrides:
            if k not in known:
                raise ConfigError(f"{prefix}.paper_overrides.{k}: unknown scenario key (known: {', '.join(sorted(known))})")
        self.scenario.validate(f"{prefix}.scenario")
        self.distribution.validate(f"{prefix}.distribution")


@dataclass
class MonteCarloConfig(TrueRhoConfig):
    """``K`` true obstacle velocities per scenario, drawn around its nominal ``rho_bar`` by the one true-rho
    sampler (:func:`learngame.game.uncertainty.sample_true_rho`: ``kind``, ``radius``, ``sigma``, ...)."""

    K: int = 2
    """Draws per scenario (each scenario is played K times, once per true rho)."""
    keep_scenario_rho: bool = True
    """Draw 0 of every scenario is its own true rho (a paper case then plays the paper's obstacle; a sampled
    scenario its distribution's ``rho_dev`` draw, as the distillation and fine-tuning data have it)."""

    def validate(self, prefix: str = "monte_carlo") -> None:
        if isinstance(self.K, bool) or not isinstance(self.K, int) or self.K < 1:
            raise ConfigError(f"{prefix}.K: must be an integer >= 1, got {self.K!r}")
        super().validate(prefix)


@dataclass
class BlockConfig:
    """A cross product of pursuers and evaders; every pairing of every block is played once."""

    name: str = "main"
    """Block name; the first block is the cross-play matrix of the report."""
    pursuers: list[str] | None = None
    """Pursuer entry names (``None``: all)."""
    evaders: list[str] | None = None
    """Evader entry names (``None``: all)."""


FAMILIES = ("confirmatory", "exploratory")


@dataclass
class ComparisonConfig:
    """A paired comparison of two strategies of one player against every opponent both of them play."""

    player: str = "pursuer"
    """Whose strategies are compared: ``pursuer`` or ``evader``."""
    a: str = ""
    """Entry name of the first strategy (differences are ``a - b``), e.g. the learned one."""
    b: str = ""
    """Entry name of the second, e.g. its expert."""
    family: str = "exploratory"
    """``confirmatory``: its ``outcomes`` against its ``opponents`` are hypotheses of the report's family (Holm
    adjustment over the whole family, one line each in the claims table); ``exploratory``: shown, labelled,
    no multiplicity control."""
    outcomes: list[str] | None = None
    """The outcomes that are hypotheses (confirmatory) or equivalence claims; ``None``: capture and pursuer
    collision."""
    opponents: list[str] | None = None
    """Opponents of the comparison (``None``: every opponent both strategies play)."""
    equivalence_margin: float | None = None
    """With a margin: the ``outcomes`` are equivalence claims, tested by TOST within ``+-margin``."""
    claim: str = ""
    """What the comparison claims, in words (the claims table's first column)."""

    def outcome_names(self) -> list[str]:
        return list(self.outcomes) if self.outcomes is not None else ["capture", "pursuer_collision"]


@dataclass
class LatencyConfig:
    """Decision latency at batch 1 (the batched latency comes from the suite's own rollouts)."""

    decisions: int = 20
    """Closed-loop decisions per strategy at batch 1 (warm starts active), against pure pursuit / flee, on the
    suite's first scenario; 0 skips it."""


@dataclass
class GalleryConfig:
    """Paper-style snapshots of the pairings that differ most."""

    pairs: int = 3
    """Comparisons (with one opponent each) shown, those with the most discordant episodes first; 0: none.
    Needs the referee states of every decision to be kept (about 120 bytes per decision)."""
    panels: int = 3
    """Snapshot panels per episode."""


@dataclass
class EvalSuiteConfig:
    """An evaluation suite: every pursuer entry against every evader entry of each block, paired."""

    name: str = "evaluate"
    """Run name (the run folder is ``runs/<name>-<timestamp>`` unless ``--out`` is given)."""
    seed: int = 0
    """Seed of the sampled scenarios and of the Monte Carlo draws (and of the bootstrap)."""
    device: str = "cpu"
    """Torch device of the games and strategies."""
    dtype: str = "float64"
    """Simulation dtype."""
    event_mode: str = "discrete"
    """Referee: ``discrete`` (the paper) or ``continuous``."""
    scenarios: ScenarioSetConfig = field(default_factory=ScenarioSetConfig)
    """Scenarios (paper cases + sampled)."""
    monte_carlo: MonteCarloConfig = field(default_factory=MonteCarloConfig)
    """True-rho draws per scenario."""
    pursuers: list[EntryConfig] = field(default_factory=lambda: [EntryConfig("P_r", "rhc"),
                                                                 EntryConfig("pure pursuit", "pure_pursuit")])
    """Pursuer entries."""
    evaders: list[EntryConfig] = field(default_factory=lambda: [EntryConfig("E_o", "rhc"), EntryConfig("flee", "flee")])
    """Evader entries."""
    blocks: list[BlockConfig] = field(default_factory=lambda: [BlockConfig()])
    """Which pairings are played (each block a cross product; duplicates are played once)."""
    comparisons: list[ComparisonConfig] = field(default_factory=list)
    """Paired comparisons (learned vs expert, DAgger vs BC, ...)."""
    deception: list[list[str]] = field(default_factory=list)
    """``[deceptive evader, original evader]`` pairs: the deception gain of every pursuer that plays both."""
    information: list[list[str]] = field(default_factory=list)
    """``[pursuer, informed pursuer]`` pairs: the value of information against every evader both play."""
    shield: list[ShieldConfig] = field(default_factory=list)
    """Shielded entries and their unshielded twins: the report's *Safety shield* section (docs/shield.md)."""
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    """Batch-1 latency measurement."""
    gallery: GalleryConfig = field(default_factory=GalleryConfig)
    """Snapshot gallery."""
    include_docs: list[str] = field(default_factory=list)
    """Markdown files (relative to the repository root) whose text the doc page includes as sections, e.g. a
    generated ``docs/expert_stalls.md``; a missing file is named as not generated yet."""
    workers: int = 1
    """Processes the pairings are spread over (1: one batched rollout in this process)."""
    figures: bool = True
    """Write the figures."""
    progress: bool = False
    """Show a progress bar."""

    def validate(self) -> None:
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"dtype: must be float32 or float64, got {self.dtype!r}")
        if self.event_mode not in ("discrete", "continuous"):
            raise ConfigError(f"event_mode: must be 'discrete' or 'continuous', got {self.event_mode!r}")
        for name, low in (("workers", 1),):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < low:
                raise ConfigError(f"{name}: must be an integer >= {low}, got {val!r}")
        self.scenarios.validate("scenarios")
        self.monte_carlo.validate("monte_carlo")
        names: dict[str, list[str]] = {}
        for player, entries in (("pursuer", self.pursuers), ("evader", self.evaders)):
            key = f"{player}s"
            if not entries:
                raise ConfigError(f"{key}: needs at least one entry")
            seen: list[str] = []
            for i, e in enumerate(entries):
                e.validate(player, f"{key}[{i}]")
                if e.label in seen:
                    raise ConfigError(f"{key}[{i}].name: duplicate entry name {e.label!r}")
                seen.append(e.label)
            names[player] = seen
        if not self.blocks:
            raise ConfigError("blocks: needs at least one block")
        for i, b in enumerate(self.blocks):
            for player in PLAYERS:
                for j, n in enumerate(getattr(b, f"{player}s") or []):
                    if n not in names[player]:
                        raise ConfigError(f"blocks[{i}].{player}s[{j}]: unknown {player} entry {n!r} (known: {names[player]})")
        from learngame.game.events import EVENTS

        for i, c in enumerate(self.comparisons):
            if c.player not in PLAYERS:
                raise ConfigError(f"comparisons[{i}].player: must be 'pursuer' or 'evader', got {c.player!r}")
            for side in ("a", "b"):
                if getattr(c, side) not in names[c.player]:
                    raise ConfigError(f"comparisons[{i}].{side}: unknown {c.player} entry {getattr(c, side)!r}")
            if c.family not in FAMILIES:
                raise ConfigError(f"comparisons[{i}].family: must be one of {FAMILIES}, got {c.family!r}")
            for j, o in enumerate(c.outcome_names()):
                if o not in EVENTS:
                    raise ConfigError(f"comparisons[{i}].outcomes[{j}]: unknown outcome {o!r} (known: {', '.join(EVENTS)})")
            other = "evader" if c.player == "pursuer" else "pursuer"
            for j, o in enumerate(c.opponents or []):
                if o not in names[other]:
                    raise ConfigError(f"comparisons[{i}].opponents[{j}]: unknown {other} entry {o!r}")
            m = c.equivalence_margin
            if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 < m < 1):
                raise ConfigError(f"comparisons[{i}].equivalence_margin: must be in (0, 1), got {m!r}")
        for field_name, player in (("deception", "evader"), ("information", "pursuer")):
            for i, pair in enumerate(getattr(self, field_name)):
                if len(pair) != 2:
                    raise ConfigError(f"{field_name}[{i}]: expected two {player} entry names, got {pair}")
                for j, n in enumerate(pair):
                    if n not in names[player]:
                        raise ConfigError(f"{field_name}[{i}][{j}]: unknown {player} entry {n!r}")
        validate_shield(self.shield, names, {"pursuer": {e.label: e.strategy for e in self.pursuers},
                                             "evader": {e.label: e.strategy for e in self.evaders}})
        from learngame.strategies.registry import reads_belief

        entries = {e.label: e for e in self.pursuers}
        for i, (base, informed) in enumerate(self.information):
            twin = entries[informed]
            # a pursuer who ignores rho_bar (pure pursuit) is his own informed twin: a second plain entry
            own_twin = not twin.informed and twin.strategy == entries[base].strategy \
                and not reads_belief("pursuer", twin.strategy)
            if not (twin.informed or own_twin):
                raise ConfigError(f"information[{i}][1]: {informed!r} is not an 'informed:' pursuer entry")


def parse_entry(text: str, player: str) -> EntryConfig:
    """``[NAME=]SPEC[@key=value...]`` -> :class:`EntryConfig` (``--pursuers`` / ``--evaders`` syntax).

    ``key`` is ``Q`` or ``uncertainty`` (pursuer only; ``uncertainty=rho_1+rho_2``) or ``name``; any other
    key is a strategy setting. Values are YAML (``@N=5``, ``@Q=2.5``). Examples: ``rhc@Q=0``,
    ``learned=checkpoint:checkpoints/pursuer_risk_dagger.pt@Q=1``, ``deceptive@alpha_o=0.5@alpha_d=0.5``.
    """
    text = text.strip()
    if not text:
        raise ConfigError(f"--{player}s: empty strategy spec")
    head, *opts = text.split("@")
    name = None
    if "=" in head:
        name, head = head.split("=", 1)
        name = name.strip() or None
    entry = EntryConfig(name=name, strategy=head.strip())
    seen: set[str] = set()
    for opt in opts:
        if "=" not in opt:
            raise ConfigError(f"--{player}s: option {opt!r} of {text!r} must look like key=value")
        k, raw = opt.split("=", 1)
        k = k.strip()
        if k in seen:
            raise ConfigError(f"--{player}s: {k!r} is given twice in {text!r}")
        seen.add(k)
        try:
            val = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ConfigError(f"--{player}s: cannot parse the value of {k!r} in {text!r}") from None
        if k == "name":
            entry.name = str(val)
        elif k == "Q":
            entry.Q = float(val) if isinstance(val, (int, float)) and not isinstance(val, bool) else val
        elif k == "uncertainty":
            entry.uncertainty = [s for s in str(val).replace(",", "+").split("+") if s]
        else:
            entry.settings[k] = val
    entry.validate(player, f"--{player}s {text!r}")
    return entry


def load_suite(path: str | Path | None = None, overrides: list[str] | None = None) -> EvalSuiteConfig:
    """An :class:`EvalSuiteConfig` from YAML (``inherit:`` supported) plus ``key=value`` overrides.

    ``path`` may be a file or a suite name under :data:`CONFIG_DIR` (``"default"``, ``"quick"``); ``None``:
    ``default``. The file's folder is remembered so relative ``checkpoint:`` paths resolve from it.
    """
    p = resolve_suite_path(path)
    cfg = load_config(EvalSuiteConfig, p, overrides)
    cfg._source = p  # type: ignore[attr-defined]
    return cfg


def resolve_suite_path(path: str | Path | None) -> Path:
    if path is None:
        return CONFIG_DIR / "default.yaml"
    p = Path(path)
    if not p.suffix and not p.exists() and (CONFIG_DIR / f"{p.name}.yaml").is_file():
        return CONFIG_DIR / f"{p.name}.yaml"
    return p


def resolve_checkpoint(spec: str, base: Path | None) -> str:
    """A strategy spec with its checkpoint file resolved (:func:`learngame.policies.checkpoint.resolve_checkpoint`:
    a relative PATH is found from the current folder, else from the suite file's folder or one of its parents,
    so ``checkpoint:checkpoints/x.pt`` works from anywhere in the repository); also behind ``shielded:``. Other
    specs, and a checkpoint not found, are returned as given."""
    if spec.startswith(SHIELDED):
        return SHIELDED + resolve_checkpoint(spec[len(SHIELDED):], base)
    if not spec.startswith(CHECKPOINT):
        return spec
    path = checkpoint_file(spec, base)
    return f"{CHECKPOINT}{path}" if path.exists() else spec


def sampled_suite(
    name: str, *, scenario: ScenarioConfig, distribution: DistributionConfig, seed: int, episodes: int,
    pursuers: list[EntryConfig], evaders: list[EntryConfig], comparisons: list[ComparisonConfig] | None = None,
    K: int = 1, true_rho: TrueRhoConfig | None = None, device: str = "cpu", dtype: str = "float64",
    event_mode: str | None = None,
) -> EvalSuiteConfig:
    """A suite of ``episodes`` scenarios sampled from ``distribution`` (seed ``seed``), each with its own true
    rho and ``K - 1`` more draws of ``true_rho``: what ``distill --evaluate`` and ``finetune --evaluate`` play.

    The same arguments give the same episodes as ``learngame evaluate`` on a suite file with these values
    (``scenarios: {paper_cases: [], sampled: episodes, ...}``), so every command prints the same rates.
    """
    mc = MonteCarloConfig(K=int(K), keep_scenario_rho=True, **(vars(true_rho) if true_rho is not None else {}))
    return EvalSuiteConfig(
        name=name, seed=int(seed), device=device, dtype=dtype, event_mode=event_mode or scenario.event_mode,
        scenarios=ScenarioSetConfig(paper_cases=[], paper_overrides={}, sampled=int(episodes), scenario=scenario,
                                    distribution=distribution),
        monte_carlo=mc, pursuers=list(pursuers), evaders=list(evaders), blocks=[BlockConfig("main")],
        comparisons=list(comparisons or []), latency=LatencyConfig(decisions=0), gallery=GalleryConfig(pairs=0),
        workers=1, figures=False, progress=False,
    )
