"""Argument types shared by the ``gcs-planner`` subcommands."""

from __future__ import annotations

import argparse
import math
from typing import Callable

__all__ = ["bounded"]


def bounded(lo: float, hi: float, what: str) -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi], else a one-line usage error naming ``what``."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{what} {text} is out of range [{lo:g}, {hi:g}]")
        return v

    return parse
