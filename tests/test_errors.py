"""One error root: every error a command tells its user about derives from GcsError and carries
the command's exit status (2: input it cannot use; 1: a run that could not go on), so the CLI has
one handler; the planner's internal failures (flown around by the loop) are not among them."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import gcs_planner
from gcs_planner.errors import BAD_INPUT, RUN_FAILED, GcsError

INPUT = [
    "log.run_config.RunConfigError",
    "log.importer.ImportError_",
    "log.autopilot_logs.LogReadError",
    "log.flight.FlightError",
    "dayopt.optimize.DayOptError",
    "dayopt.guess.SeedError",
    "survey.mission.SurveyError",
    "forecast.model.ForecastError",
    "tools.replay.ReplayError",
    "tools.dialect.DialectError",
    "tools.report.ReportError",
    "tools.export.ExportError",
    "live.foxglove.LiveError",
]
RUN = [
    "log.reader.RecordingError",
    "log.encoding.RecorderError",
    "log.writer.RecorderIOError",
    "link.LinkTimeout",
    "link.PlanUplinkError",
    "standard_link.CommandRefused",
    "runs.rehearse.RehearsalError",
]
INTERNAL = ["nmpc.solver.NmpcError", "nmpc.compiled.CompileError", "link.BadTelemetry"]


def _cls(path: str) -> type:
    mod, name = path.rsplit(".", 1)
    return getattr(importlib.import_module(f"gcs_planner.{mod}"), name)


@pytest.mark.parametrize(("path", "status"), [(p, BAD_INPUT) for p in INPUT] + [(p, RUN_FAILED) for p in RUN])
def test_each_user_facing_error_has_the_root_and_its_exit_status(path: str, status: int) -> None:
    cls = _cls(path)
    assert issubclass(cls, GcsError) and cls.exit_status == status


def test_no_other_error_class_escapes_the_root() -> None:
    """Every exception class the package defines is in one of the lists above (a new one must
    be placed: under the root, or declared internal)."""
    listed = {_cls(p) for p in INPUT + RUN + INTERNAL}
    found = set()
    for info in pkgutil.walk_packages(gcs_planner.__path__, "gcs_planner."):
        mod = importlib.import_module(info.name)
        for obj in vars(mod).values():
            if (
                isinstance(obj, type)
                and issubclass(obj, Exception)
                and not issubclass(obj, Warning)
                and obj.__module__ == info.name
            ):
                found.add(obj)
    roots = {c for c in found if c.__module__ == "gcs_planner.errors"}
    unplaced = {c for c in found - listed - roots if not any(issubclass(c, x) for x in listed)}
    assert unplaced == set(), sorted(f"{c.__module__}.{c.__name__}" for c in unplaced)
