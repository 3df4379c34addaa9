"""CasADi functions called on numpy arrays in place: no conversion to and from ``DM``.

Calling a CasADi ``Function`` with numpy arrays converts every element on the way in and out
(SWIG's typemaps). The real-time step's QP and the NLP's functions exchange some 60 000 numbers
a step, so that conversion cost milliseconds of each step. ``Function.buffer()`` evaluates on
memory the caller owns; :class:`BufferedFunction` keeps one float64 array per input and output,
copies a call's arguments into them and returns copies of the outputs: the same function on the
same numbers, so the same results to the last bit (tests/test_nmpc_rti.py), without the
conversion.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["BufferedFunction"]


class BufferedFunction:
    """``f`` called by keyword like CasADi's ``Function`` (an input left out takes ``f``'s default),
    returning ``{output name: float64 array of its nonzeros}`` (copies: the next call does not
    change them); :meth:`stats` are the last call's (``Function.stats``).  Not thread safe."""

    def __init__(self, f: Any) -> None:
        self.f = f
        self.names_in = list(f.name_in())
        self.names_out = list(f.name_out())
        self._default = [float(f.default_in(i)) for i in range(f.n_in())]
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._index = {name: i for i, name in enumerate(self.names_in)}
        self._buf: Any = None

    def __call__(self, **args: Any) -> dict[str, np.ndarray]:
        """By input name, like ``nlpsol``'s solvers: ``{output name: nonzeros}``."""
        self._run({self._index[name]: value for name, value in args.items()})  # KeyError: not f's input
        return {name: r.copy() for name, r in zip(self.names_out, self._out)}

    def call(self, *args: Any) -> list[np.ndarray]:
        """By position (every input): the outputs' nonzeros in order."""
        if len(args) != len(self._in):
            raise TypeError(f"{self.f.name()} takes {len(self._in)} inputs, not {len(args)}")
        self._run(dict(enumerate(args)))
        return [r.copy() for r in self._out]

    def _run(self, given: dict[int, Any]) -> None:
        for i, a in enumerate(self._in):
            if i not in given:
                a.fill(self._default[i])
                continue
            v = np.asarray(given[i], dtype=float).reshape(-1)
            if v.size != a.size:
                raise ValueError(f"{self.f.name()}: input {self.names_in[i]} has {v.size} values, not {a.size}")
            a[:] = v
        # a buffer a call, its arrays set each call: one buffer evaluated again on
        # the arrays set once gave HPIPM's second QP other iterates (tests/test_nmpc_rti.py)
        self._buf, run = self.f.buffer()
        for i, a in enumerate(self._in):
            if a.size:
                self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._out):
            if r.size:
                self._buf.set_res(i, memoryview(r))
        run()
        if self._buf.ret():
            raise RuntimeError(f"{self.f.name()}: evaluation failed (status {self._buf.ret()})")

    def stats(self) -> dict[str, Any]:
        """The last call's statistics (``Function.stats``); empty before the first call."""
        return dict(self._buf.stats()) if self._buf is not None else {}
