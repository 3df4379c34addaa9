"""Pick the math library for a model expression: the same code runs on floats, numpy arrays
and CasADi symbols (docs/design.md: one model for simulation and optimisation).

Python floats go to :mod:`math` (fastest for scalars), arrays to :mod:`numpy`, CasADi
``SX``/``MX``/``DM`` to :mod:`casadi`.  The helpers here are smooth where the optimiser
differentiates them.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["lib", "smooth_max0", "is_symbolic", "fmin", "fmax", "clip", "where"]


def is_symbolic(*xs: Any) -> bool:
    """True when any argument is a CasADi type (SX, MX, DM)."""
    return any(type(x).__module__.startswith("casadi") for x in xs)


def lib(*xs: Any) -> ModuleType:
    """The module whose ``sin``, ``cos``, ``exp``, ``sqrt``, ``log10`` fit the arguments."""
    if is_symbolic(*xs):
        import casadi

        return casadi
    if all(isinstance(x, (int, float)) for x in xs):
        return math
    return np


def smooth_max0(x: Any, width: float) -> Any:
    """Smooth max(x, 0): 0.5 (x + sqrt(x^2 + width^2)); differentiable everywhere.

    Within ``width`` of zero it rounds the corner; far from it the error is width^2/(4|x|).
    """
    m = lib(x)
    return 0.5 * (x + m.sqrt(x * x + width * width))


def fmin(a: Any, b: Any) -> Any:
    """Element-wise minimum on floats, arrays or CasADi symbols."""
    m = lib(a, b)
    if m is math:
        return min(a, b)
    return m.fmin(a, b)


def fmax(a: Any, b: Any) -> Any:
    """Element-wise maximum on floats, arrays or CasADi symbols."""
    m = lib(a, b)
    if m is math:
        return max(a, b)
    return m.fmax(a, b)


def clip(x: Any, lo: Any, hi: Any) -> Any:
    """min(max(x, lo), hi) on floats, arrays or CasADi symbols."""
    return fmin(fmax(x, lo), hi)


def where(cond: Any, a: Any, b: Any) -> Any:
    """``a`` where ``cond`` else ``b`` (CasADi ``if_else``; not differentiable in ``cond``)."""
    m = lib(cond, a, b)
    if m is math:
        return a if cond else b
    if m is np:
        return np.where(cond, a, b)
    return m.if_else(cond, a, b)
