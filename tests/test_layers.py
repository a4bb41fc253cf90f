"""The import rules of docs/design.md, "The layers": imports point down only, the runtime stays
deployable, and the CLI loads heavy modules only in the subcommands that need them."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
assert _spec is not None and _spec.loader is not None
graph_tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(graph_tool)

FORBIDDEN = {
    "follower_firmware": {"torch", "gymnasium", "swarm_sitl", "leader_brain",
                          "stable_baselines3", "matplotlib"},
    "swarm_sitl": {"torch", "gymnasium", "leader_brain", "stable_baselines3", "matplotlib"},
    "leader_brain/runtime": {"torch", "gymnasium", "swarm_sitl", "stable_baselines3",
                             "matplotlib", "tensorboard", "tqdm"},
}
HEAVY = ("torch", "stable_baselines3", "gymnasium", "tensorboard", "matplotlib")


def _modules() -> dict[str, Path]:
    return {graph_tool.module_name(ROOT, p): p for pkg in graph_tool.PACKAGES
            for p in sorted((ROOT / pkg).rglob("*.py"))}


def _top_imports(path: Path) -> set[str]:
    return {name.split(".")[0] for name in graph_tool.imports_of(path)}


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_layers_do_not_import_upper_ones(package: str) -> None:
    bad = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        hit = _top_imports(path) & FORBIDDEN[package]
        if hit:
            bad[str(path.relative_to(ROOT))] = sorted(hit)
    assert bad == {}


def test_runtime_imports_only_numpy_the_firmware_and_itself() -> None:
    """... and onnxruntime, in the one module that runs .onnx policies (imported there only
    when such a policy is loaded: see test_fly_dry_run_imports_nothing_optional)."""
    std = set(sys.stdlib_module_names)
    seen: dict[str, set[str]] = {}
    for mod, path in _modules().items():
        if mod.startswith("leader_brain.runtime"):
            names = graph_tool.imports_of(path)
            allowed = std | {"numpy", "__future__", "follower_firmware"}
            if mod == "leader_brain.runtime.onnx_policy":
                allowed.add("onnxruntime")
            foreign = {n for n in names if n.split(".")[0] not in allowed
                       and not n.startswith("leader_brain.runtime")}
            if foreign:
                seen[mod] = foreign
    assert seen == {}


def test_no_import_circle_and_no_upward_import() -> None:
    mods = _modules()
    deps: dict[str, set[str]] = {}
    for mod, path in mods.items():
        found = set()
        for name in graph_tool.imports_of(path):
            while name and name not in mods:
                name = name.rpartition(".")[0]
            if name and name != mod:
                found.add(name)
        deps[mod] = found
    assert graph_tool.sccs(deps) == []
    upward = [(m, d) for m, ds in deps.items() for d in ds
              if graph_tool.layer_of(d) > graph_tool.layer_of(m)]
    assert upward == []


def test_learning_imports_the_world_model_not_its_processes() -> None:
    """The envs and trainers need the world's rules and vehicle simulations, never the SITL's
    sockets and processes: those stay importable without anything the learning layer pulls."""
    bad = {}
    for mod, path in _modules().items():
        if mod.startswith("leader_brain.learning"):
            hit = {n for n in graph_tool.imports_of(path)
                   if n.startswith("swarm_sitl.processes")}
            if hit:
                bad[mod] = sorted(hit)
    assert bad == {}


def test_only_the_link_module_touches_pymavlink() -> None:
    users = [str(p.relative_to(ROOT)) for p in _modules().values()
             if "pymavlink" in _top_imports(p)]
    assert users == ["follower_firmware/link.py"]


def _loaded_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sorted(sys.modules)))"],
        capture_output=True, text=True, timeout=120, check=True, cwd=ROOT).stdout
    return {m.split(".")[0] for m in out.split()}


def test_building_the_cli_parser_imports_nothing_heavy() -> None:
    loaded = _loaded_after("from leader_brain.cli import build_parser\nbuild_parser()")
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


def test_monitor_help_imports_no_torch() -> None:
    code = ("import contextlib, io\nfrom leader_brain.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n        main(['monitor', '--help'])\n    except SystemExit:\n        pass\n"
            "assert 'usage: swarm monitor' in out.getvalue()")
    loaded = _loaded_after(code)
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))


def test_fly_imports_nothing_optional() -> None:
    code = ("import contextlib, io\nfrom leader_brain.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n        main(['fly', '--help'])\n    except SystemExit:\n        pass\n"
            "assert 'usage: swarm fly' in out.getvalue()\n"
            "import leader_brain.runtime.fly, leader_brain.commands.fly")
    loaded = _loaded_after(code)
    optional = {*HEAVY, "onnxruntime", "onnx", "jsbsim"}
    assert loaded.isdisjoint(optional), sorted(loaded & optional)


@pytest.mark.parametrize("module", ["leader_brain.runtime.leader_process",
                                    "leader_brain.runtime.fly",
                                    "leader_brain.sitl.flight", "swarm_sitl.processes.vehicle",
                                    "swarm_sitl.processes.radio"])
def test_what_flies_and_the_sitl_import_no_torch(module: str) -> None:
    loaded = _loaded_after(f"import {module}")
    assert loaded.isdisjoint(HEAVY), sorted(loaded & set(HEAVY))
