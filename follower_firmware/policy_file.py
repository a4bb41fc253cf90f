"""Reading a policy folder, torch-free and below every runtime that flies one: numpy only.

A policy folder holds ``weights.npz`` and ``policy.json``. The leader's runtime
(``leader_brain.runtime.policy``) and each follower's actor
(``follower_firmware.dec_actor``) read it through these two functions, so a damaged file
is refused with the same one line wherever it is loaded. The constants are the numbers
every policy's observations are read with, here and in the torch actors.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT_VERSION = 1
WEIGHTS_FILE = "weights.npz"
META_FILE = "policy.json"
OBS_CLIP = 10.0
"""raw observations are clipped to +-OBS_CLIP (both observation layouts)"""
NORM_CLIP = 10.0
"""normalized observations are clipped to +-NORM_CLIP (in numpy and in the torch actor)"""
NORM_EPS = 1e-8


class PolicyFileError(ValueError):
    """A policy folder is missing, incomplete, or was written by an incompatible version."""


def check_format(meta: dict[str, Any], where: str | Path) -> None:
    """PolicyFileError unless this build reads the file's format version."""
    if meta.get("format_version") != FORMAT_VERSION:
        raise PolicyFileError(
            f"{where}: policy format {meta.get('format_version')!r}, this build reads "
            f"{FORMAT_VERSION}; re-export it with this version"
        )


def read_meta_file(d: Path) -> dict[str, Any]:
    """The checked ``policy.json`` of folder ``d``; PolicyFileError saying what is wrong."""
    try:
        meta: dict[str, Any] = json.loads((d / META_FILE).read_text())
    except FileNotFoundError as exc:
        raise PolicyFileError(f"{d}: not a policy folder (no {META_FILE})") from exc
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{d / META_FILE}: not valid JSON ({exc})") from exc
    except (OSError, UnicodeDecodeError) as exc:  # a directory, unreadable, not UTF-8
        raise PolicyFileError(f"{d / META_FILE}: cannot be read ({type(exc).__name__})") from exc
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{d / META_FILE}: must be a JSON object, got "
                              f"{type(meta).__name__}")
    check_format(meta, d)
    return meta


def read_weights(d: Path) -> dict[str, np.ndarray]:
    """The arrays of a policy folder's ``weights.npz``; PolicyFileError naming what is wrong
    with the file."""
    try:
        with np.load(d / WEIGHTS_FILE, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError as exc:
        raise PolicyFileError(f"{d / WEIGHTS_FILE}: no weights file") from exc
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        # numpy reads a non-archive as a pickle it refuses: say what it means for the user
        raise PolicyFileError(f"{d / WEIGHTS_FILE}: not a readable .npz archive (damaged? "
                              f"export the policy again; {type(exc).__name__})") from exc
