"""``qcar bench`` and ``qcar report`` (the benchmark runner and its report)."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add the benchmark's subcommands to the ``qcar`` parser."""
