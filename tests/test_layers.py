"""The package's layers (STYLE.md): no import circle, function-level imports included, and who may import what.

The graph is read from the source with ``ast`` (every ``import`` / ``from ... import`` anywhere in a module), so a
deferred import inside a function counts as much as a top-level one.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = "ego_lightning"
ROOT = Path(__file__).resolve().parent.parent / PKG

GROUND = ("classes", "config", "utils")
"""The ground floor: ``utils/`` imports nothing of the package but ``classes`` and ``config``."""

RULES: dict[str, tuple[str, ...]] = {
    # layer: the layers it must never import
    "utils": ("world", "sim", "data", "models", "modules", "callbacks", "evaluation", "checkpoints", "pipeline",
              "train", "eval", "rollout", "tables", "stages"),
    "world": ("sim", "data", "models", "modules", "callbacks", "pipeline", "train", "eval", "rollout", "tables"),
    "evaluation": ("world", "sim", "data", "models", "modules", "callbacks", "checkpoints", "pipeline", "train",
                   "eval", "rollout", "tables"),
    "models": ("modules", "data", "callbacks", "sim", "pipeline", "train", "eval", "rollout", "tables"),
    "data": ("models", "modules", "callbacks", "pipeline", "train", "eval", "rollout", "tables"),
    "sim": ("modules", "callbacks", "pipeline", "train", "eval", "rollout", "tables"),
    "checkpoints": ("modules", "callbacks", "pipeline", "train", "eval", "rollout", "tables"),
    "modules": ("callbacks", "pipeline", "train", "eval", "rollout", "tables"),
    "callbacks": ("pipeline", "train", "eval", "rollout", "tables"),
    # the deployed perception (ONNX Runtime + numpy): the ground floor only, so a robot without torch can run it
    "deploy": ("world", "sim", "data", "models", "modules", "callbacks", "evaluation", "checkpoints", "pipeline",
               "train", "eval", "rollout", "tables", "stages", "export", "predict", "utils.run", "utils.hashing",
               "utils.stages"),
}


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, name: str | None = None) -> set[str]:
    """Every ``ego_lightning`` module a file imports (relative imports resolved), at any depth of the file;
    ``name``: the file's module name (default: from its place in the package)."""
    name = name or module_name(path)
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == PKG}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != PKG:
                continue
            out.add(mod)
            for a in node.names:  # ``from ego_lightning.data import videos`` imports the submodule
                if (ROOT.parent / (mod.replace(".", "/") + f"/{a.name}.py")).is_file() or \
                        (ROOT.parent / (mod.replace(".", "/") + f"/{a.name}/__init__.py")).is_file():
                    out.add(f"{mod}.{a.name}")
    out.discard(name)
    return out


def import_graph() -> dict[str, set[str]]:
    return {module_name(p): imports_of(p) for p in sorted(ROOT.rglob("*.py"))}


def layer(mod: str) -> str:
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else ""


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def broken_rules(graph: dict[str, set[str]]) -> list[str]:
    bad = []
    for mod, deps in sorted(graph.items()):
        src = layer(mod)
        for dep in sorted(deps):
            dst = layer(dep)
            if not dst or dst == src:
                continue
            if src == "utils" and dst not in GROUND:
                bad.append(f"{mod} -> {dep} (utils/ imports only classes, config and utils)")
            elif any(dep == f"{PKG}.{r}" or dep.startswith(f"{PKG}.{r}.") for r in RULES.get(src, ())):
                bad.append(f"{mod} -> {dep} ({src}/ must not import {dep[len(PKG) + 1:]})")
    return bad


def test_the_checker_sees_function_level_imports_and_cycles(tmp_path):
    """The checker itself: a deferred import inside a function is an edge, and a two-module loop is a cycle."""
    code = "def f():\n    from ego_lightning.data import videos\n    import ego_lightning.models.regressor\n"
    p = tmp_path / "probe.py"
    p.write_text(code)
    deps = imports_of(p, "ego_lightning.utils.probe")
    assert {"ego_lightning.data.videos", "ego_lightning.models.regressor"} <= deps
    assert broken_rules({"ego_lightning.utils.x": deps}) != []
    assert cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]


def test_no_import_cycle():
    found = cycles(import_graph())
    assert not found, "import cycles in ego_lightning/: " + "; ".join(" <-> ".join(c) for c in found)


def test_layers_hold():
    bad = broken_rules(import_graph())
    assert not bad, "layer rules broken:\n" + "\n".join(bad)
