"""Issue 11: input checked before anything starts, in one line and without a traceback: a UDP
port already in use, numbers out of range or not finite, unreadable files and directories."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from gcs_planner.cli import main as gcs_main
from sitl_aircraft.link import Link, LinkError


def _listening() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


def test_a_second_listener_on_a_port_is_an_error_naming_the_port():
    first = Link("udpin:127.0.0.1:0", source_system=255, source_component=190)
    port = first.local_address[1]
    try:
        with pytest.raises(LinkError) as ei:
            Link(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
        assert f"UDP port {port}" in str(ei.value) and "in use" in str(ei.value)
    finally:
        first.close()


def test_fly_on_a_port_in_use_is_one_line_and_exit_1(capsys, tmp_path):
    s, port = _listening()
    try:
        assert gcs_main(["fly", "--connect", f"udpin:127.0.0.1:{port}", "--no-signing", "--hours", "0.1", "--out", str(tmp_path)]) == 1
    finally:
        s.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"UDP port {port}" in err[0] and "Traceback" not in err[0]
