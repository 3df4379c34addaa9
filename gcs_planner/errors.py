"""The root of the errors a ground-station user can meet, and the exit status each gives.

Every error a command reports to its user derives from :class:`GcsError` (beside the standard
base it had: ``ValueError``, ``TimeoutError``...), so ``gcs-planner`` has one handler: the
message on one line, the class's :attr:`~GcsError.exit_status`.  The aircraft's own
configuration errors (:class:`sitl_aircraft.params.ConfigError`) and the operating system's
(``OSError``) are the two others it catches.
"""

from __future__ import annotations

__all__ = ["BAD_INPUT", "RUN_FAILED", "GcsError", "InputError", "RunError"]

#: Exit status of a command given input it cannot use (a bad option, file or recording).
BAD_INPUT = 2
#: Exit status of a run that could not go on (the vehicle gone, the recording unwritable).
RUN_FAILED = 1


class GcsError(Exception):
    """An error the user is told about in one line; ``exit_status`` is the command's."""

    exit_status: int = BAD_INPUT


class InputError(GcsError):
    """Input the command cannot use: exit status :data:`BAD_INPUT`."""

    exit_status = BAD_INPUT


class RunError(GcsError):
    """A run that could not go on: exit status :data:`RUN_FAILED`."""

    exit_status = RUN_FAILED
