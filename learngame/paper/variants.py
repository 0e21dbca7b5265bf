"""The investigation variants behind ``docs/paper_reproduction.md``: data in ``configs/paper/variants/``.

A variant replays one paper case with ``key=value`` overrides and/or the pursuer's sensitivity time counted
from the current decision (:class:`learngame.strategies.wrappers.HorizonRelativeTime`). The table is the YAML
file :data:`VARIANTS_FILE`, read through the typed-YAML engine (:mod:`learngame.infra.config`: a bad key or
value fails with one line naming it); :func:`learngame.paper.run.run_variant` plays one. No torch here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

from learngame.infra.config import ConfigError, load_config
from learngame.paper.cases import CASE_NAMES, CONFIG_DIR

VARIANTS_FILE = CONFIG_DIR / "variants" / "investigation.yaml"
"""The shipped variant table (``configs/paper/variants/investigation.yaml``)."""


@dataclass(frozen=True)
class Variant:
    """One experiment on a case: config overrides and/or the horizon-relative sensitivity time."""

    label: str
    """Name of the row (``--variants nd1_rel,lm_alt``)."""
    case: str
    """The paper case it replays (:data:`learngame.paper.cases.CASE_NAMES`)."""
    overrides: tuple[str, ...] = ()
    """``key=value`` overrides of the case's config."""
    relative_time: bool = False
    """Run the pursuer through :class:`~learngame.strategies.wrappers.HorizonRelativeTime`."""
    question: str = ""
    """What the variant asks (a column of the table)."""


@dataclass
class VariantTable:
    """A variants file: the rows, in the table's order."""

    variants: list[Variant] = field(default_factory=list)

    def validate(self) -> None:
        seen = set()
        for i, v in enumerate(self.variants):
            if v.case not in CASE_NAMES:
                raise ConfigError(f"variants[{i}].case: unknown case {v.case!r}; choose from {', '.join(CASE_NAMES)}")
            if v.label in seen:
                raise ConfigError(f"variants[{i}].label: {v.label!r} is given twice")
            seen.add(v.label)


def load_variants(path=VARIANTS_FILE) -> tuple[Variant, ...]:
    """The variants of a YAML file (default: the shipped table)."""
    return tuple(load_config(VariantTable, path).variants)


@cache
def shipped_variants() -> tuple[Variant, ...]:
    """The shipped table, read once."""
    return load_variants()


def select_variants(spec: str | None, variants: tuple[Variant, ...] | None = None) -> list[Variant]:
    """Variants from a comma-separated list of labels (``all``: every one) of ``variants`` (default: shipped)."""
    table = shipped_variants() if variants is None else variants
    if not spec or spec == "all":
        return list(table)
    by = {v.label: v for v in table}
    out = []
    for name in (s.strip() for s in spec.split(",")):
        if name not in by:
            raise ConfigError(f"--variants: unknown variant {name!r}; choose from all, "
                              f"{', '.join(v.label for v in table)}")
        out.append(by[name])
    return out
