"""The typed-YAML engine: dataclass schemas from YAML (``inherit:``), ``key=value`` overrides, one-line errors.

Generic: it knows no schema of the game. A config is a dataclass whose fields carry a docstring-style comment
under them; :func:`load_config` reads YAML, applies the overrides, builds the dataclass with
:func:`from_dict` (every value coerced to its annotated type) and calls its ``validate()``. Errors raise
:class:`ConfigError` whose message starts with the offending key (``scenario.Q: ...``) so the CLI can print
one clear line. A dataclass may accept a shorter YAML form through a ``from_yaml(value, key)`` classmethod
(a list for a 2-D point, a string for a strategy spec; it returns ``None`` when the form is not its own).
The game's schemas are :mod:`learngame.game.config`. Stdlib and PyYAML only: importable before torch.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from learngame.infra.resources import find


class ConfigError(ValueError):
    """A configuration value is unknown, malformed or out of range; the message names the key.

    The message is one line of at most :data:`MESSAGE_LIMIT` characters (values in it are quoted with
    :func:`quote`, so a huge or alias-expanded value never floods a terminal).
    """

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message, MESSAGE_LIMIT))


QUOTE_LIMIT = 200
"""Most characters of a value quoted in an error message."""
MESSAGE_LIMIT = 1000
"""Most characters of a :class:`ConfigError` message."""
MAX_YAML_VALUES = 100_000
"""Most values (scalars, lists, mappings) a YAML document may hold, every alias counted at each use: a
larger document is refused, so a few-hundred-byte alias bomb cannot expand to gigabytes."""
MAX_YAML_DEPTH = 64
"""Deepest nesting of lists/mappings a YAML document may have (aliases followed)."""
MAX_INHERIT_DEPTH = 32
"""Longest ``inherit:`` chain."""
MAX_CONFIG_BYTES = 10_000_000
"""Largest config file read."""
INT_RANGE = (-(2**63), 2**63)
"""Integers in configs must fit in a signed 64-bit integer (seeds, counts): ``[lo, hi)``."""


def one_line(text: Any, limit: int = MESSAGE_LIMIT) -> str:
    """``text`` on one line (whitespace runs collapsed), shortened to ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


_REPR = reprlib.Repr()
_REPR.maxstring = QUOTE_LIMIT
_REPR.maxother = QUOTE_LIMIT
_REPR.maxlong = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 12
_REPR.maxlevel = 4


def quote(value: Any, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)`` for an error message, at most ``limit`` characters.

    Built with :mod:`reprlib`, which stops early, so quoting a huge value costs no more than a short one.
    """
    return one_line(_REPR.repr(value), limit)


# --------------------------------------------------------------------------------------------------
# Generic dataclass <-> dict machinery
# --------------------------------------------------------------------------------------------------


def finite(val: Any, key: str) -> None:
    """ConfigError naming ``key`` unless ``val`` is a finite int or float (not a bool)."""
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        raise ConfigError(f"{key}: must be a finite number, got {quote(val)}")


def int64(val: Any, key: str) -> None:
    """ConfigError naming ``key`` unless ``val`` is an integer that fits in 64 bits."""
    if isinstance(val, bool) or not isinstance(val, int):
        raise ConfigError(f"{key}: expected an integer, got {quote(val)}")
    if not INT_RANGE[0] <= val < INT_RANGE[1]:
        raise ConfigError(f"{key}: integer out of range (must fit in 64 bits: [-2**63, 2**63)), got {quote(val)}")


def at_least(value: int, low: int, key: str) -> None:
    """``value`` is an integer ``>= low``, else ConfigError naming ``key`` (a check every schema shares)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(f"{key}: must be an integer >= {low}, got {value!r}")


def coerce(tp: Any, value: Any, key: str) -> Any:
    """Convert a YAML value to the annotated type ``tp``, raising ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: cannot interpret {quote(value)}")
    if dataclasses.is_dataclass(tp):
        short = getattr(tp, "from_yaml", None)
        if short is not None and not isinstance(value, (dict, tp)):
            built = short(value, key)  # the schema's own short form (a list, a string), or None
            if built is not None:
                return built
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {quote(value)}")
        return from_dict(tp, value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {quote(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {quote(value)}")
        return [coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value)] if args else list(value)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {quote(value)}")
        return dict(value)
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-6" (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{key}: expected a number, got {quote(value)}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {quote(value)}")
        return float(value)
    if tp is int:
        int64(value, key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true/false, got {quote(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {quote(value)}")
        return value
    return value


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping; unknown keys raise ConfigError naming the full key."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if k not in names:
            raise ConfigError(f"{key}: unknown key (known: {', '.join(sorted(names))})")
        kwargs[k] = coerce(hints[k], v, key)
    return cls(**kwargs)


def to_dict(obj: Any) -> Any:
    """JSON/YAML-able plain data from a (nested) dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (["a", "b", "c"], yaml-parsed value)."""
    if "=" not in text:
        raise ConfigError(f"{quote(text)}: override must look like key=value")
    key, raw = text.split("=", 1)
    if not key.strip():
        raise ConfigError(f"{quote(text)}: empty key in override")
    key = key.strip()
    value = _parse_yaml(raw, key)
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply dotted ``key=value`` overrides to a nested plain mapping (copy)."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for i, part in enumerate(path[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"{'.'.join(path[: i + 1])}: is not a mapping, cannot set {'.'.join(path)}")
            node = nxt
        node[path[-1]] = value
    return data


def override_subtree(overrides: list[str], key: str) -> Any:
    """What the ``key=value`` overrides set at dotted ``key`` (``None`` if none of them touches it).

    ``override_subtree(["pursuer.settings.N=5"], "pursuer.settings") == {"N": 5}``.
    """
    parts = key.split(".")
    picked = [o for o in overrides if "=" in o and o.split("=", 1)[0].strip().split(".")[: len(parts)] == parts]
    if not picked:
        return None
    node: Any = apply_overrides({}, picked)
    for p in parts:
        node = node.get(p) if isinstance(node, dict) else None
    return node


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader that measures the document while composing it.

    Every node's size (values below it, aliases counted at each use) and depth are computed from its
    children's as it is composed, so an alias bomb or a 20000-deep list is refused with one line before
    anything is expanded, and nothing recurses deeper than :data:`MAX_YAML_DEPTH` levels.
    """

    def __init__(self, stream: str, where: str) -> None:
        super().__init__(stream)
        self._where = where
        self._level = 0
        self._measure: dict[int, tuple[int, int]] = {}

    def _fail(self, what: str, mark: Any) -> None:
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{self._where}: {what}{at}")

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._level += 1
        try:
            if self._level > MAX_YAML_DEPTH:
                self._fail(f"YAML nested deeper than {MAX_YAML_DEPTH} levels", self.peek_event().start_mark)
            node = super().compose_node(parent, index)
        finally:
            self._level -= 1
        if id(node) not in self._measure:  # an alias returns its anchor's node, measured already
            if isinstance(node, yaml.SequenceNode):
                kids = node.value
            elif isinstance(node, yaml.MappingNode):
                kids = [x for kv in node.value for x in kv]
            else:
                kids = []
            size = 1 + sum(self._measure[id(k)][0] for k in kids)
            depth = 1 + max((self._measure[id(k)][1] for k in kids), default=0)
            self._measure[id(node)] = (min(size, MAX_YAML_VALUES + 1), depth)
            if size > MAX_YAML_VALUES:
                self._fail(f"YAML expands to more than {MAX_YAML_VALUES} values (aliases counted at each use); refused",
                           node.start_mark)
            if depth > MAX_YAML_DEPTH:
                self._fail(f"YAML nested deeper than {MAX_YAML_DEPTH} levels (aliases followed)", node.start_mark)
        return node


def _parse_yaml(text: str, where: str) -> Any:
    """Parse one YAML document with :class:`_BoundedLoader`; every failure is one ConfigError line."""
    loader = None
    try:
        loader = _BoundedLoader(text, where)  # the reader already checks the characters here
        return loader.get_single_data()
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = e.problem or e.context or e.__class__.__name__
        raise ConfigError(f"{where}: invalid YAML{at}: {what}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{where}: invalid YAML ({one_line(e, QUOTE_LIMIT)})") from None
    except RecursionError:  # defence in depth: the loader's own limits should make this unreachable
        raise ConfigError(f"{where}: YAML nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a YAML config file (``inherit: base.yaml`` merges a base file beneath it, recursively).

    Refuses, with one line naming the file: missing, unreadable, binary or oversized files, invalid or
    oversized YAML, a top level that is not a mapping, ``inherit:`` cycles and chains deeper than
    :data:`MAX_INHERIT_DEPTH`.
    """
    path = Path(path)
    if not path.exists():  # a shipped config by name (paper/DOC_colli) or by its configs/... path
        path = find("configs", path) or path
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, not a config file")
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    resolved = path.resolve()
    if resolved in _chain:
        cycle = " -> ".join(p.name for p in (*_chain[_chain.index(resolved):], resolved))
        raise ConfigError(f"{path}: inherit cycle ({cycle})")
    if len(_chain) >= MAX_INHERIT_DEPTH:
        raise ConfigError(f"{path}: inherit chain longer than {MAX_INHERIT_DEPTH} files")
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{path}: config file larger than {MAX_CONFIG_BYTES} bytes; refused")
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config file ({e.strerror or e.__class__.__name__})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{path}: not a UTF-8 text (YAML) file (byte 0x{raw[e.start]:02x} at offset {e.start})"
        ) from None
    data = _parse_yaml(text, str(path))
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    inherit = data.pop("inherit", None)
    if inherit is not None:
        if not isinstance(inherit, str) or not inherit:
            raise ConfigError(f"{path}: inherit: expected a file name, got {quote(inherit)}")
        base = load_yaml((path.parent / inherit).resolve(), (*_chain, resolved))
        data = deep_merge(base, data)
    return data


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` merged into ``base`` (mappings merged recursively, anything else replaced); a new dict."""
    out = dict(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(cls: type, path: str | Path | None = None, overrides: list[str] | None = None) -> Any:
    """Load dataclass ``cls`` from YAML (``inherit: other.yaml`` merges a base file) plus overrides."""
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    cfg = from_dict(cls, data)
    if hasattr(cfg, "validate"):
        cfg.validate()
    return cfg


def check_device(value: Any, key: str = "device") -> str | None:
    """``value`` if torch can allocate on it here, else ConfigError naming ``key``: a typo (``banana``), a
    device this build or machine lacks (``cuda`` on a CPU box, ``cuda:7`` on a one-GPU machine).

    Imports torch (only commands that are about to use it call this). ``None`` passes (the default device).
    """
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{key}: expected a torch device name such as cpu or cuda, got {quote(value)}")
    import torch

    try:
        dev = torch.device(value)
    except (RuntimeError, ValueError, TypeError):
        raise ConfigError(f"{key}: {quote(value)} is not a torch device (e.g. cpu, cuda, cuda:1)") from None
    try:
        torch.empty(0, device=dev)
    except (RuntimeError, AssertionError, ValueError) as e:
        first = one_line(str(e).splitlines()[0] if str(e) else type(e).__name__, QUOTE_LIMIT)
        raise ConfigError(f"{key}: cannot use device {quote(value)} on this machine ({first})") from None
    return value


