"""The import contract (issue 18): the library is a stack of layers and every import points down it.

:data:`LAYERS` is the one statement of the order, lowest first. A module may import modules of its own entry
and of every layer below its own; the entries of one layer are siblings that must not import each other; the
jobs (the recipes) are imported by nothing but the CLI, except by the pipeline (``learngame.jobs.pipeline``), the one
recipe made of recipes, which sits in a layer of its own above the jobs it composes. Every ``import`` counts, function-level ones included
(a deferred import is a dependency all the same), read from the AST, so the check needs no import of torch.
Each module must have a layer and each ``learngame`` name it imports must exist in this tree
(an import of a moved module would otherwise resolve, in a development venv, to another checkout).
``.ci/run`` runs this file with the rest of the suite; :func:`test_an_upward_import_fails` injects violations.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("learngame",)
"""Top-level packages whose modules the contract covers."""

LAYERS: tuple[tuple[str, ...], ...] = (
    ("learngame.infra",),  # knows nothing of the game: YAML engine, files, runs, digests, threads, backends
    ("learngame.game",),  # the paper's math, information sets, scenarios, the game's schemas
    ("learngame.data", "learngame.plotting"),  # expert datasets; every figure (draws what it is handed)
    ("learngame.strategies.base",),  # the Strategy interface and the belief-free baselines
    ("learngame.experts", "learngame.policies"),  # the RHC solvers; the learned policies (independent)
    ("learngame.rollout",),  # the one rollout engine
    ("learngame.shield",),  # the safety shield (wraps a strategy, plays through the rollout's latency)
    ("learngame.simulate",),  # closed-loop simulation on the rollout
    ("learngame.strategies",),  # the registry: every strategy above by name
    ("learngame.envs",),  # torchrl / gymnasium / PettingZoo views
    ("learngame.paper",),  # the paper's cases, their variants, tables and runner
    ("learngame.evaluation",),  # the one evaluation path
    ("learngame.training",),  # losses, fit loop, differentiable rollouts, run bookkeeping
    ("learngame.limits",),  # work bounds of the commands
    ("learngame.exploit",),  # best responses and exploitability (plays through evaluation; the trainer handed in)
    ("learngame.jobs", "learngame.jobs.generate", "learngame.jobs.distill", "learngame.jobs.finetune"),  # the recipes
    ("learngame.jobs.pipeline",),  # the one recipe made of recipes (generate -> distill -> finetune -> evaluate)
    ("learngame.commands",),  # one module per CLI subcommand
    ("learngame.cli", "learngame"),  # the CLI and the lazy facade
    ("learngame.__main__",),  # python -m learngame
)
"""Layers, lowest first; each entry a module or package prefix (the longest matching prefix places a module;
a top-level package's name places only its ``__init__``)."""

JOBS = ("learngame.jobs",)
"""The recipes: imported only by :data:`CLI`."""
CLI = ("learngame.commands", "learngame.cli", "learngame.__main__")

ALLOWED: dict[tuple[str, str], str] = {}
"""(importer, imported) pairs exempt from the order, each with its reason; an unused entry fails the test."""


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def read_sources(root: Path = ROOT) -> dict[str, tuple[str, bool]]:
    """``{module name: (source, is_package)}`` of every module of :data:`PACKAGES` under ``root``."""
    out = {}
    for pkg in PACKAGES:
        for p in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" not in p.parts:
                out[module_name(p, root)] = (p.read_text(encoding="utf-8"), p.name == "__init__.py")
    return out


def layer_of(module: str) -> tuple[int, int] | None:
    """(layer index, entry index) of ``module``: its longest matching prefix in :data:`LAYERS`."""
    best = None
    for i, layer in enumerate(LAYERS):
        for j, prefix in enumerate(layer):
            inside = module == prefix or (prefix not in PACKAGES and module.startswith(prefix + "."))
            if inside and (best is None or len(prefix) > best[0]):
                best = (len(prefix), i, j)
    return None if best is None else best[1:]


def bound_names(source: str) -> set[str]:
    """Names a package's ``__init__`` can hand out: every identifier and string constant in it (a PEP 562
    ``__getattr__`` table names its attributes as strings)."""
    names = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, ast.alias):
            names.add((node.asname or node.name).split(".")[0])
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            names.add(node.value)
    return names


def imports_of(module: str, source: str, is_package: bool, known: set[str],
               bound: dict[str, set[str]]) -> list[tuple[int, str]]:
    """``(line, imported module)`` of every import in ``source`` that names a module of :data:`PACKAGES`.

    ``from P import N`` names ``P.N`` when that is a module of the tree, else ``P`` when ``P`` defines ``N``
    (``bound``: :func:`bound_names` of each package), else the missing module ``P.N``; relative imports are
    resolved against ``module``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - node.level + 1]
                base = ".".join([*pkg, base] if base else pkg)
            names = []
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in known or base not in bound or a.name in bound[base]:
                    names.append(sub if sub in known else base)
                else:  # neither a submodule nor a name the package defines: a module that is not here
                    names.append(sub)
        else:
            continue
        found += [(node.lineno, n) for n in names if n.split(".")[0] in PACKAGES]
    return found


def violations(sources: dict[str, tuple[str, bool]]) -> list[str]:
    """Every breach of the contract in ``sources`` (see :func:`read_sources`), one line each."""
    known = set(sources)
    bound = {m: bound_names(src) for m, (src, is_pkg) in sources.items() if is_pkg}
    bad, used = [], set()
    for mod in sources:
        if layer_of(mod) is None:
            bad.append(f"{mod}: in no layer of tests/test_layout.py LAYERS")
    for mod, (src, is_pkg) in sources.items():
        here = layer_of(mod)
        for line, target in imports_of(mod, src, is_pkg, known, bound):
            where = f"{mod}:{line} imports {target}"
            if target not in known:
                bad.append(f"{where}: no such module in this tree")
                continue
            there = layer_of(target)
            if here is None or there is None or mod == target:
                continue
            pair = next(((m, t) for m, t in ALLOWED if (mod == m or mod.startswith(m + "."))
                         and (target == t or target.startswith(t + "."))), None)
            if pair is not None:
                used.add(pair)
                continue
            if any(target == j or target.startswith(j + ".") for j in JOBS) and not any(
                    mod == c or mod.startswith(c + ".") for c in (*CLI, *JOBS)):
                bad.append(f"{where}: a job is imported by the CLI only")
            elif there[0] > here[0]:
                bad.append(f"{where}: upward ({' / '.join(LAYERS[there[0]])} is above {' / '.join(LAYERS[here[0]])})")
            elif there[0] == here[0] and there[1] != here[1]:
                bad.append(f"{where}: siblings {LAYERS[here[0]][here[1]]} and {LAYERS[there[0]][there[1]]} "
                           "are independent")
    bad += [f"ALLOWED {m} -> {t}: no such import any more; drop the entry" for m, t in ALLOWED if (m, t) not in used]
    return bad


def test_imports_only_go_down():
    bad = violations(read_sources())
    assert not bad, "import contract broken:\n" + "\n".join(bad)


@pytest.mark.parametrize("module, line, message", [
    ("learngame.game.dynamics", "    from learngame.evaluation import stats\n", "upward"),  # deferred import
    ("learngame.infra.config", "import learngame.game.events\n", "upward"),
    ("learngame.experts.problems", "from learngame.policies import features\n", "independent"),
    ("learngame.evaluation.stats", "from learngame.jobs.distill import distill\n", "CLI only"),
    ("learngame.jobs.distill", "from learngame.jobs.generate import chunk_seed\n", "independent"),  # job -> job
    ("learngame.jobs.finetune", "    from learngame.jobs.pipeline import plan\n", "upward"),  # a job -> the pipeline
    ("learngame.evaluation.harness", "    from learngame.jobs.pipeline import plan\n", "CLI only"),
    ("learngame.rollout", "from learngame.progress import say\n", "no such module"),
    ("learngame.cli", "    from learngame import runs\n", "no such module"),  # runs moved to learngame.infra
    ("learngame.plotting.scene", "from learngame.simulate import simulate\n", "upward"),  # plotting plays nothing
    ("learngame.plotting.evaluation", "    from learngame.evaluation.harness import evaluate\n", "upward"),
    ("learngame.plotting.style", "from learngame.data import records\n", "independent"),
    ("learngame.paper.run", "    from learngame.evaluation import report\n", "upward"),
    ("learngame.commands.simulate", "    from learngame.plots import game_label\n", "no such module"),  # moved
])
def test_an_upward_import_fails(module, line, message):
    sources = read_sources()
    src, is_pkg = sources[module]
    if line.startswith(" "):
        line = "def _injected():\n" + line
    sources[module] = (src + "\n" + line, is_pkg)
    bad = violations(sources)
    assert len(bad) == 1 and module in bad[0] and message in bad[0], bad


def test_every_module_has_a_layer():
    sources = read_sources()
    sources["learngame.newthing"] = ("", False)
    assert violations(sources) == ["learngame.newthing: in no layer of tests/test_layout.py LAYERS"]


def test_the_tests_mirror_the_package():
    """Every test folder (but ``fixtures``) is named for a subpackage of ``learngame``; tests at the top are
    the cross-cutting ones (CLI, wheel, docs, layout)."""
    packages = {p.name for p in (ROOT / "learngame").iterdir() if (p / "__init__.py").is_file()}
    folders = {p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name not in ("fixtures", "__pycache__")}
    assert folders and folders <= packages, sorted(folders - packages)
    for folder in folders:
        assert list((ROOT / "tests" / folder).glob("test_*.py")), f"tests/{folder}/ holds no test file"
