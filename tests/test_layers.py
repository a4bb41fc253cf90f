"""The import rules of DESIGN.md section 2: imports point down only."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN = {
    "follower_firmware": {"torch", "gymnasium", "swarm_sitl", "leader_brain",
                          "stable_baselines3"},
    "swarm_sitl": {"torch", "leader_brain", "stable_baselines3"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_layers_do_not_import_upper_ones(package: str) -> None:
    bad = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        hit = _imports(path) & FORBIDDEN[package]
        if hit:
            bad[str(path.relative_to(ROOT))] = sorted(hit)
    assert bad == {}


def test_only_the_link_module_touches_pymavlink() -> None:
    users = [str(p.relative_to(ROOT)) for pkg in ("follower_firmware", "swarm_sitl",
                                                   "leader_brain")
             for p in sorted((ROOT / pkg).rglob("*.py")) if "pymavlink" in _imports(p)]
    assert users == ["follower_firmware/link.py"]
