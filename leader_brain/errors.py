"""Errors the CLI prints as one line (exit code 2), raised anywhere in ``leader_brain``."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input: printed as one line, exit code 2, no traceback."""
