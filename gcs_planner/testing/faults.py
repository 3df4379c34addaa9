"""Test hooks of the ground station: failures injected on purpose, never configuration.

A :class:`FaultInjection` is handed to :func:`gcs_planner.runs.rehearse.rehearse` or
:class:`gcs_planner.loop.PlannerLoop` by a test or a study of the failure policy; it is not
part of any configuration file and is not recorded in ``/config`` (a recording of a faulted
run says so in its events: every injected failure is a ``solver-failure`` or
``chunk-resent`` event).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

__all__ = ["FaultInjection", "NO_FAULTS"]


@dataclass(frozen=True)
class FaultInjection:
    """``fail_solves``: planner calls (0-based) that fail, warm and cold, so the loop flies its
    failure policy; ``drop_chunks``: (n-th plan uplinked, 1-based; chunk index) pairs whose
    first send is dropped, so the vehicle reports them missing and they are resent;
    ``lose_plans``: plans uplinked (n-th, 1-based) none of whose chunks ever get through."""

    fail_solves: tuple[int, ...] = ()
    drop_chunks: tuple[tuple[int, int], ...] = ()
    lose_plans: tuple[int, ...] = ()

    def chunk_filter(self) -> Callable[[int, int, int], bool] | None:
        """The link's ``chunk_filter(plan_id, chunk, attempt) -> send?`` for ``drop_chunks`` and
        ``lose_plans``."""
        if not self.drop_chunks and not self.lose_plans:
            return None
        drops, lost, seen = set(self.drop_chunks), set(self.lose_plans), []

        def send(plan_id: int, chunk: int, attempt: int) -> bool:
            if plan_id not in seen:
                seen.append(plan_id)
            n = seen.index(plan_id) + 1
            return n not in lost and not (attempt == 0 and (n, chunk) in drops)

        return send


#: No fault (the default everywhere).
NO_FAULTS = FaultInjection()
