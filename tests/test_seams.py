"""Every link, record sink and planner offers what the planner loop asks of it
(gcs_planner/seams.py, gcs_planner.planners.Planner): each member by name, each method with
parameters the loop's calls fit, each attribute set by the class or its constructor."""

from __future__ import annotations

import ast
import inspect
import textwrap
import typing

import pytest

from gcs_planner.dayopt.planner import DayOptimalPlanner
from gcs_planner.link import VehicleLink
from gcs_planner.log.writer import Recorder
from gcs_planner.memory_link import MemoryLink, MemoryRecorder
from gcs_planner.planners import BaselinePlanner, NmpcPlanner, Planner
from gcs_planner.seams import PlannerLink, RecordSink
from gcs_planner.standard_link import StandardLink


def _protocol_members(proto: type) -> tuple[dict[str, inspect.Signature], set[str]]:
    """(methods and properties with their signatures, plain attributes) a protocol declares."""
    methods, attrs = {}, set(typing.get_type_hints(proto, include_extras=False))
    for name, obj in vars(proto).items():
        if name.startswith("_"):
            continue
        if isinstance(obj, property):
            attrs.add(name)
        elif inspect.isfunction(obj):
            methods[name] = inspect.signature(obj)
    return methods, attrs - set(methods)


def _instance_attributes(cls: type) -> set[str]:
    """Names the class defines or its ``__init__`` assigns to ``self``."""
    names = {n for k in cls.__mro__ for n in vars(k)}
    init = cls.__dict__.get("__init__")
    if init is not None:
        tree = ast.parse(textwrap.dedent(inspect.getsource(init)))
        for node in ast.walk(tree):
            targets = (
                node.targets
                if isinstance(node, ast.Assign)
                else [node.target]
                if isinstance(node, ast.AnnAssign)
                else []
            )
            for t in targets:
                for e in t.elts if isinstance(t, ast.Tuple) else [t]:
                    if isinstance(e, ast.Attribute) and isinstance(e.value, ast.Name) and e.value.id == "self":
                        names.add(e.attr)
    return names


def _fits(impl: inspect.Signature, proto: inspect.Signature) -> str | None:
    """Why a call made the protocol's way would not fit ``impl`` (None: it fits)."""
    params = list(impl.parameters.values())
    var_kw = any(p.kind is p.VAR_KEYWORD for p in params)
    names = {p.name for p in params}
    for p in list(proto.parameters.values())[1:]:
        if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        if p.name not in names and not var_kw:
            return f"takes no {p.name!r}"
    wanted = {p.name for p in proto.parameters.values()}
    for p in params[1:]:
        if p.default is p.empty and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and p.name not in wanted:
            return f"requires {p.name!r}, which the loop does not pass"
    return None


def _check(cls: type, proto: type) -> list[str]:
    methods, attrs = _protocol_members(proto)
    have = _instance_attributes(cls)
    problems = [f"{cls.__name__} lacks {a}" for a in sorted(attrs) if a not in have]
    for name, sig in methods.items():
        impl = getattr(cls, name, None)
        if impl is None:
            problems.append(f"{cls.__name__} lacks {name}()")
        elif callable(impl) and not isinstance(impl, property):
            why = _fits(inspect.signature(impl), sig)
            if why:
                problems.append(f"{cls.__name__}.{name} {why}")
    return problems


@pytest.mark.parametrize("cls", [VehicleLink, StandardLink, MemoryLink])
def test_every_link_is_a_planner_link(cls: type) -> None:
    assert _check(cls, PlannerLink) == []


@pytest.mark.parametrize("cls", [Recorder, MemoryRecorder])
def test_every_record_sink_takes_the_loops_writes(cls: type) -> None:
    assert _check(cls, RecordSink) == []


@pytest.mark.parametrize("cls", [BaselinePlanner, NmpcPlanner, DayOptimalPlanner])
def test_every_planner_is_a_planner(cls: type) -> None:
    assert _check(cls, Planner) == []


def test_the_check_finds_a_missing_member_and_a_call_that_does_not_fit() -> None:
    class HalfLink:
        def __init__(self) -> None:
            self.state = None

        def pump(self, timeout: float = 0.0) -> int:  # no max_frames
            return 0

    problems = _check(HalfLink, PlannerLink)
    assert "HalfLink lacks drains_while_solving" in problems and "HalfLink lacks send_forecast()" in problems
    assert "HalfLink.pump takes no 'max_frames'" in problems
