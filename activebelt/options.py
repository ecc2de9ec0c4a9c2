"""Argument types that more than one subcommand takes."""

from __future__ import annotations

import argparse


def seed(text: str) -> int:
    """A sensor-noise seed: an integer >= 0 (numpy's SeedSequence takes no negative seeds)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is negative")
    return v
