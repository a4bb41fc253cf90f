"""Errors the CLI prints as one line (exit code 2), raised anywhere in ``leader_brain``."""

from __future__ import annotations

PACKAGE = "swarm-sitl"
"""the distribution name, for install hints"""
EXTRA_OF = {"torch": "train", "gymnasium": "train", "stable_baselines3": "train",
            "tensorboard": "train", "matplotlib": "train", "tqdm": "train",
            "onnx": "deploy", "onnxruntime": "deploy"}
"""optional modules -> the extra that installs them (pyproject.toml)"""
CORE = ("numpy", "pymavlink", "jsbsim")
"""what the core install brings; missing, the install is broken"""


class UserError(Exception):
    """A mistake in the user's input: printed as one line, exit code 2, no traceback."""


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line hint for a module an extra or the core install provides, or None."""
    top = (exc.name or "").split(".")[0]
    if top in CORE:
        return (f"{top} is not installed, but the core install brings it: reinstall with "
                f"pip install '{PACKAGE}'")
    extra = EXTRA_OF.get(top)
    if extra is None:
        return None
    return (f"this command needs the [{extra}] extra ({top} is not installed): "
            f"pip install '{PACKAGE}[{extra}]'")
