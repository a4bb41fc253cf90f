"""``swarm export RUN --to DEST [--format npz|onnx]``: a run's policy as a deployable file.

``npz`` (the default, and what ``make policy`` ships) writes a policy folder (``weights.npz`` +
``policy.json``) that the numpy runtime flies; ``onnx`` writes one ``.onnx`` file holding the
normalization, the network, the clip and the action scaling, with the metadata inside,
for onnxruntime or any ONNX runtime. Either way the metadata (task, comm variant, observation
layout, action scale, config hash, format version) travels with the file and is checked at
load, and the exported policy is checked against the numpy runtime and the torch actor
(when torch is installed) on random and recorded observations: the export fails past 1e-5.

A residual policy exports its own correction only: the scripted controller it corrects is
numpy code and stays outside the file; ``swarm fly`` and ``swarm eval`` add it from the
metadata.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path
from typing import Any

from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from leader_brain.bridge import mission_from_scenario
from leader_brain.errors import UserError
from leader_brain.runtime.policy import (
    META_FILE,
    NORM_CLIP,
    NORM_EPS,
    ONNX_SUFFIX,
    NumpyPolicy,
    PolicyFileError,
    load_npz_policy,
    read_meta,
    resolve_policy_dir,
)
from leader_brain.runtime.policy_check import load_checked_policy
from swarm_sitl.model.config import TASKS, load_scenario

FORMATS = ("npz", "onnx")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser("export", help="a run's policy as a deployable npz folder or .onnx file",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="run folder (or policy folder)")
    p.add_argument("--to", type=Path, required=True,
                   help="destination: a policy folder (npz) or a file ending in .onnx")
    p.add_argument("--format", choices=FORMATS, default=None,
                   help="npz or onnx (default: onnx when --to ends in .onnx, else npz)")
    p.add_argument("--no-check", action="store_true",
                   help="skip the parity check against numpy and torch")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def _format_of(args: argparse.Namespace) -> str:
    fmt: str = args.format or ("onnx" if str(args.to).endswith(ONNX_SUFFIX) else "npz")
    if fmt == "onnx" and not str(args.to).endswith(ONNX_SUFFIX):
        raise UserError(f"--to {args.to}: an ONNX export is one file ending in {ONNX_SUFFIX}")
    if fmt == "npz" and str(args.to).endswith(ONNX_SUFFIX):
        raise UserError(f"--to {args.to}: an npz export is a folder; use --format onnx")
    return fmt


def _write_npz(src: Path, policy: NumpyPolicy, dest: Path) -> None:
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(src, dest)
    # bake the normalizer's constants into the file instead of leaving them to the code
    meta = {**policy.meta, "norm_clip": policy.meta.get("norm_clip", NORM_CLIP),
            "norm_eps": policy.meta.get("norm_eps", NORM_EPS)}
    (dest / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")


def _export_dec(args: argparse.Namespace, src: Path, fmt: str) -> int:
    """A decentralized policy (six actors): an npz folder, checked against the torch actor."""
    if fmt == "onnx":
        raise UserError(f"{src}: a decentralized policy exports as an npz folder only")
    try:
        policy = load_dec_policy(src)
    except PolicyFileError as exc:
        raise UserError(str(exc)) from exc
    dest = Path(args.to)
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(src, dest)
    result: dict[str, Any] = {"source": str(src), "to": str(dest), "format": fmt,
                              "kind": "dec", "task": policy.meta.get("task"),
                              "comm_variant": policy.meta.get("comm_variant"),
                              **policy.residual_settings()}
    if not args.no_check:
        try:
            from leader_brain.learning.dec_policy_file import dec_parity
        except ImportError:  # the core install has no torch to compare with
            bad = None
        else:
            bad = dec_parity(load_dec_policy(dest))
        result["parity_torch"] = bad
        if bad is not None and bad > 1e-5:
            raise UserError(f"{dest}: the export differs from the torch actor by {bad:.2e} "
                            "(> 1e-05); not fit to fly")
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"exported {src} -> {dest} (npz, decentralized: six actors; task {result['task']}, "
          f"comm {result['comm_variant']}); max |action difference| from the torch actor: "
          f"{result.get('parity_torch', 'not checked')}")
    if policy.residual:
        print(f"residual policy: each UAV's actor corrects its own {policy.residual} command "
              f"(numpy, outside the file): clip({policy.residual} + {policy.residual_scale} "
              f"* actor, +-limits)" + ("" if policy.residual_leader else
                                       "; the leader flies its command unchanged"))
    return 0


def _describe(result: dict[str, Any]) -> list[str]:
    lines = [f"parity, max |action difference| from the numpy runtime "
             f"(tolerance {result['tolerance']:g}):"]
    for name in ("random", "recorded"):
        row = result[name]
        peers = "   ".join(
            f"{peer} {'not installed' if row[peer] is None else format(row[peer], '.2e')}"
            for peer in ("onnxruntime", "torch") if peer in row)
        lines.append(f"  {name:<8} ({row['observations']} obs): {peers}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Validate the source policy by loading it, write the export, check its parity."""
    fmt = _format_of(args)
    src = resolve_policy_dir(args.run)
    if is_dec_policy(src):
        return _export_dec(args, src, fmt)
    try:
        # the check every command runs (limits: those of the task it was trained for)
        task = str(read_meta(src).get("task") or "keep")
        mission = mission_from_scenario(load_scenario(task)) if task in TASKS else None
        load_checked_policy(src, mission, task)
        policy = load_npz_policy(src)
    except PolicyFileError as exc:
        raise UserError(str(exc)) from exc
    dest = Path(args.to)
    if fmt == "onnx":
        from leader_brain.learning.onnx_export import export_onnx
        export_onnx(policy, dest)
        size_kb = dest.stat().st_size / 1024
    else:
        _write_npz(src, policy, dest)
        size_kb = sum(f.stat().st_size for f in dest.iterdir()) / 1024
    result: dict[str, Any] = {"source": str(src), "to": str(dest), "format": fmt,
                              "size_kb": round(size_kb, 1)}
    for key in ("task", "comm_variant", "config_hash", "residual", "residual_scale"):
        result[key] = policy.meta.get(key)
    if not args.no_check:
        from leader_brain.learning.parity import parity, worst
        check = parity(policy, dest if fmt == "onnx" else None)
        result["parity"] = check
        bad = worst(check)
        if bad > check["tolerance"]:
            if fmt == "onnx":
                dest.unlink()
            raise UserError(f"{dest}: the export differs from the numpy runtime by {bad:.2e} "
                            f"(> {check['tolerance']:g}); not fit to fly")
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"exported {src} -> {dest} ({size_kb:.0f} kB, {fmt}; task {result['task']}, comm "
          f"{result['comm_variant'] or 'protocol'}, config {result['config_hash']})")
    if "parity" in result:
        print("\n".join(_describe(result["parity"])))
    if result["residual"]:
        print(f"residual policy: the file holds the policy's correction only; the pilot adds "
              f"controller {result['residual']!r} (numpy, outside the file): "
              f"clip({result['residual']} + {result['residual_scale']} * policy, +-limits)")
    return 0
