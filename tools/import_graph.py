"""Print the project's import graph figures: files per package, circles, upward imports.

``python tools/import_graph.py [ROOT]`` reads every ``.py`` under ``follower_firmware``,
``swarm_sitl`` and ``leader_brain`` (no code is run), resolves absolute imports between
modules, including those inside functions, and prints:

* files and lines per (sub-)package;
* import circles (strongly connected components of more than one module);
* upward imports: an import from a lower layer to a higher one (docs/design.md, "The layers");
* what the leader runtime imports from outside the standard library.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

PACKAGES = ("follower_firmware", "swarm_sitl", "leader_brain")
LAYERS = (
    ("follower_firmware",),
    ("swarm_sitl", "swarm_sitl.model"),
    ("swarm_sitl.backends", "swarm_sitl.autopilots"),
    ("swarm_sitl.processes",),
    ("leader_brain.errors", "leader_brain.runtime"),
    ("leader_brain.bridge",),
    ("leader_brain.learning",),
    ("leader_brain.sitl",),
    ("leader_brain.bench",),
    ("leader_brain",),
    ("leader_brain.commands", "leader_brain.cli"),
)
"""lowest first; a module may import its own layer or the ones below it. A module belongs
to the layer of its longest matching prefix (plain ``leader_brain`` holds what the old flat
layout kept there)."""
RUNTIME = "leader_brain.runtime"


def module_name(root: Path, path: Path) -> str:
    """Dotted module name of a file under ``root``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every absolute module name imported anywhere in a file."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def layer_of(module: str) -> int | None:
    """Index in LAYERS, or None for a module outside them."""
    best: tuple[int, int] | None = None
    for i, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None or len(p) > best[1]):
                best = (i, len(p))
    return None if best is None else best[0]


def sccs(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components (Tarjan), only those with more than one node."""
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main(argv: list[str]) -> int:
    """Print the figures for the tree at ``argv[0]`` (default: this checkout)."""
    root = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent
    files = {module_name(root, p): p
             for pkg in PACKAGES for p in sorted((root / pkg).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for mod, path in files.items():
        deps = set()
        for name in imports_of(path):
            while name and name not in files:
                name = name.rpartition(".")[0]
            if name and name != mod:
                deps.add(name)
        graph[mod] = deps
    per_pkg: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for mod, path in files.items():
        pkg = ".".join(mod.split(".")[:2]) if mod.startswith("leader_brain.") else mod.split(".")[0]
        if path.name != "__init__.py" and pkg in files and files[pkg].name != "__init__.py":
            pkg = mod.split(".")[0]
        per_pkg[pkg][0] += 1
        per_pkg[pkg][1] += len(path.read_text().splitlines())
    print("files per package (files, lines):")
    for pkg in sorted(per_pkg):
        print(f"  {pkg:<28} {per_pkg[pkg][0]:>3} {per_pkg[pkg][1]:>6}")
    circles = sccs(graph)
    print(f"import circles: {len(circles)}")
    for comp in circles:
        print("  " + " <-> ".join(comp))
    upward = [(m, d) for m, deps in graph.items() for d in sorted(deps)
              if layer_of(m) is not None and layer_of(d) is not None
              and layer_of(d) > layer_of(m)]  # type: ignore[operator]
    print(f"upward imports: {len(upward)}")
    for m, d in sorted(upward):
        print(f"  {m} -> {d}")
    external: set[str] = set()
    for mod, path in files.items():
        if mod.startswith(RUNTIME):
            external |= {n.split(".")[0] for n in imports_of(path)}
    std = set(sys.stdlib_module_names)
    print("runtime imports outside the standard library: "
          + ", ".join(sorted(external - std - {"leader_brain"})))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
