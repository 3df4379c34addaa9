"""The shipped dialect module is what mavgen makes of hale.xml, and its ids are free."""

from __future__ import annotations

import re
from pathlib import Path

import pymavlink

from sitl_aircraft.dialect import MSG_ID_PLAN_ACK, MSG_ID_PLAN_CHUNK, MSG_ID_STATE, hale
from sitl_aircraft.dialect.generate import PY_PATH, XML_PATH, generate


def test_regeneration_gives_the_shipped_file():
    assert generate() == PY_PATH.read_text(encoding="utf-8")
    assert "os.environ" not in PY_PATH.read_text(encoding="utf-8").split("MAVLINK_IGNORE_CRC", 2)[1][:200]
    assert hale.MAVLINK_IGNORE_CRC is False


def test_ids_are_free_in_every_shipped_dialect():
    ours = {MSG_ID_PLAN_CHUNK, MSG_ID_PLAN_ACK, MSG_ID_STATE}
    assert ours == {54000, 54001, 54002}
    shipped = Path(pymavlink.__file__).parent / "dialects" / "v20"
    for xml in shipped.glob("*.xml"):
        ids = {int(i) for i in re.findall(r'<message id="(\d+)"', xml.read_text(encoding="utf-8", errors="replace"))}
        assert not ids & ours, xml.name
    assert "<include>common.xml</include>" in XML_PATH.read_text()


def test_payloads_fit_and_mavlink2():
    mav = hale.MAVLink(None, 1, 1)
    assert hale.WIRE_PROTOCOL_VERSION == "2.0"
    for cls in (
        hale.MAVLink_hale_plan_chunk_message,
        hale.MAVLink_hale_plan_ack_message,
        hale.MAVLink_hale_state_message,
    ):
        assert cls.unpacker.size <= 255, cls.msgname
    raw = hale.MAVLink_hale_plan_ack_message(1, 1, 5, 4, 19, 1 << 63, 3).pack(mav)
    m = hale.MAVLink(None, 2, 1).parse_buffer(raw)[0]
    assert m.missing_mask == 1 << 63 and raw[0] == 0xFD
