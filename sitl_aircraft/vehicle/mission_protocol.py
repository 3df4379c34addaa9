"""The vehicle's side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html)
for the three mission types: flight plan (0), fence (1) and rally points (2).

What the vehicle holds:

* **mission** -- empty: the vehicle flies time-tagged plans (HALE_PLAN_CHUNK), not mission items.
* **fence** -- one ``MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION`` item, the station: param1 the station
  radius (STN_RADIUS, m), x/y the station centre (latitude/longitude, degE7), frame
  ``MAV_FRAME_GLOBAL``.
* **rally** -- empty: the failsafe orbits the station centre.

Downloads (MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT or the legacy
MISSION_REQUEST -> MISSION_ITEM_INT, the ground station's MISSION_ACK) are answered request by
request and keep no state, so a ground station that vanishes mid-download leaves nothing behind.

Uploads (MISSION_COUNT from the ground station; the vehicle requests each item with
MISSION_REQUEST_INT and ends with a MISSION_ACK):

* mission or rally with items: the first item is refused, MAV_MISSION_UNSUPPORTED_FRAME for a
  frame that is not global (nor MAV_FRAME_MISSION), else MAV_MISSION_UNSUPPORTED (no mission
  item is flown); an empty upload (count 0) is accepted (it clears what is already empty).
* fence: exactly one circle inclusion is accepted and sets STN_RADIUS live (the breach monitor,
  the SYS_STATUS fence bits and the next fence download follow).  Refused: more than one item
  (MAV_MISSION_NO_SPACE, at the count), an empty fence (MAV_MISSION_DENIED: the station cannot
  be removed; FENCE_ENABLE 0 turns its monitor off), another command (MAV_MISSION_UNSUPPORTED),
  a non-global frame (MAV_MISSION_UNSUPPORTED_FRAME), a radius STN_RADIUS refuses
  (MAV_MISSION_INVALID_PARAM1) and a centre more than :data:`CENTRE_TOLERANCE_M` from the
  station centre (MAV_MISSION_INVALID_PARAM5_X / _PARAM6_Y: the centre is the origin of the
  vehicle's and the planner's local frame and does not move).
* one upload at a time: a MISSION_COUNT from another ground station meanwhile gets
  MAV_MISSION_DENIED; from the same one it restarts the upload.
* out-of-sequence items are dropped and the expected one requested again.
* an item not received within :data:`ITEM_TIMEOUT_S` wall seconds is requested again, up to
  :data:`MAX_RETRIES` times; then the upload is cancelled (MISSION_ACK
  MAV_MISSION_OPERATION_CANCELLED, a STATUSTEXT) and nothing changes.  Protocol timeouts are
  wall time (they protect the vehicle from a silent peer), whatever the pacing of vehicle time.

MISSION_CLEAR_ALL: accepted for mission and rally (already empty), MAV_MISSION_DENIED for the
fence and for MAV_MISSION_TYPE_ALL (the station cannot be removed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

from ..dialect import hale
from .clock import WallClock

__all__ = [
    "ITEM_TIMEOUT_S",
    "MAX_RETRIES",
    "CENTRE_TOLERANCE_M",
    "MissionProtocol",
    "check_fence_item",
    "check_plan_item",
]

#: Wall seconds the vehicle waits for a requested item before it asks again (the spec's
#: timeout for mission items), and how often it asks again before it cancels the upload.
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
#: How far an uploaded fence circle's centre may lie from the station centre, m.
CENTRE_TOLERANCE_M = 1.0

_GLOBAL_FRAMES = frozenset(
    (
        hale.MAV_FRAME_GLOBAL,
        hale.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        hale.MAV_FRAME_GLOBAL_INT,
        hale.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        hale.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        hale.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    )
)
_TYPES = (hale.MAV_MISSION_TYPE_MISSION, hale.MAV_MISSION_TYPE_FENCE, hale.MAV_MISSION_TYPE_RALLY)
_EARTH_RADIUS_M = 6371008.8  # mean radius: a 1 m tolerance needs no ellipsoid


@dataclass(frozen=True)
class Item:
    """One mission item as received (MISSION_ITEM_INT, or MISSION_ITEM with x/y in degrees
    converted to degE7)."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


def check_plan_item(item: Item) -> int:
    """The MAV_MISSION_RESULT for an item of a mission or rally upload: never accepted."""
    if item.frame not in _GLOBAL_FRAMES and item.frame != hale.MAV_FRAME_MISSION:
        return hale.MAV_MISSION_UNSUPPORTED_FRAME
    return hale.MAV_MISSION_UNSUPPORTED


def check_fence_item(item: Item, centre_e7: tuple[int, int]) -> int:
    """The MAV_MISSION_RESULT for the one item of a fence upload (ACCEPTED if it is a circle
    inclusion about the station centre; the radius is checked by the parameter)."""
    if item.command != hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION:
        return hale.MAV_MISSION_UNSUPPORTED
    if item.frame not in _GLOBAL_FRAMES:
        return hale.MAV_MISSION_UNSUPPORTED_FRAME
    lat0 = math.radians(centre_e7[0] * 1e-7)
    north = math.radians((item.x - centre_e7[0]) * 1e-7) * _EARTH_RADIUS_M
    east = math.radians((item.y - centre_e7[1]) * 1e-7) * _EARTH_RADIUS_M * math.cos(lat0)
    if abs(north) > CENTRE_TOLERANCE_M:
        return hale.MAV_MISSION_INVALID_PARAM5_X
    if abs(east) > CENTRE_TOLERANCE_M:
        return hale.MAV_MISSION_INVALID_PARAM6_Y
    return hale.MAV_MISSION_ACCEPTED


@dataclass
class _Upload:
    src: tuple[int, int]
    mission_type: int
    count: int
    seq: int = 0
    asked_wall: float = 0.0
    retries: int = 0


class MissionProtocol:
    """The mission protocol of one vehicle (see the module docstring).

    ``send`` puts a message on the link, ``text`` sends a STATUSTEXT (severity, text),
    ``centre_e7`` is the station centre (lat, lon degE7), ``radius`` reads the station radius
    (m) and ``set_radius`` sets it, returning (accepted, reason).  Handlers return False for a
    frame they ignore (not for this vehicle, no transfer it belongs to)."""

    def __init__(
        self,
        *,
        send: Callable[[Any], None],
        text: Callable[[int, str], None],
        wall: WallClock,
        centre_e7: tuple[int, int],
        radius: Callable[[], float],
        set_radius: Callable[[float], tuple[bool, str]],
    ) -> None:
        self._send = send
        self._text = text
        self.wall = wall
        self.centre_e7 = centre_e7
        self._radius = radius
        self._set_radius = set_radius
        self.upload: _Upload | None = None
        self.uploads_accepted = 0
        self.uploads_refused = 0
        self.uploads_cancelled = 0

    # -- what the vehicle holds -------------------------------------------------------------
    def items(self, mission_type: int) -> list[Any]:
        """The items held for ``mission_type`` as MISSION_ITEM_INT messages (addressed to 0)."""
        if mission_type != hale.MAV_MISSION_TYPE_FENCE:
            return []
        lat, lon = self.centre_e7
        return [
            hale.MAVLink_mission_item_int_message(
                0,
                0,
                0,
                hale.MAV_FRAME_GLOBAL,
                hale.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                0,
                1,
                float(self._radius()),
                0.0,
                0.0,
                0.0,
                lat,
                lon,
                0.0,
                hale.MAV_MISSION_TYPE_FENCE,
            )
        ]

    def _ack(self, src: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(hale.MAVLink_mission_ack_message(src[0], src[1], result, mission_type))

    # -- download ---------------------------------------------------------------------------
    def on_request_list(self, m: Any, src: tuple[int, int]) -> bool:
        mt = int(getattr(m, "mission_type", 0))
        if mt not in _TYPES:
            self._ack(src, hale.MAV_MISSION_UNSUPPORTED, mt)
            return True
        self._send(hale.MAVLink_mission_count_message(src[0], src[1], len(self.items(mt)), mt))
        return True

    def on_request_item(self, m: Any, src: tuple[int, int]) -> bool:
        """MISSION_REQUEST_INT, or the legacy MISSION_REQUEST (answered the same way, with
        MISSION_ITEM_INT, as the spec says)."""
        mt = int(getattr(m, "mission_type", 0))
        up = self.upload
        if up is not None and up.src == src and up.mission_type == mt:
            return False  # a request during our own upload: a confused peer, ignored
        if mt not in _TYPES:
            self._ack(src, hale.MAV_MISSION_UNSUPPORTED, mt)
            return True
        items = self.items(mt)
        seq = int(m.seq)
        if not 0 <= seq < len(items):
            self._ack(src, hale.MAV_MISSION_INVALID_SEQUENCE, mt)
            return True
        it = items[seq]
        it.target_system, it.target_component, it.seq = src[0], src[1], seq
        self._send(it)
        return True

    def on_ack(self, m: Any, src: tuple[int, int]) -> bool:
        """The ground station's MISSION_ACK ending a download: nothing to do (no state)."""
        return True

    # -- upload -----------------------------------------------------------------------------
    def on_count(self, m: Any, src: tuple[int, int]) -> bool:
        mt, count = int(getattr(m, "mission_type", 0)), int(m.count)
        up = self.upload
        if up is not None and up.src != src:
            self._ack(src, hale.MAV_MISSION_DENIED, mt)  # one upload at a time
            return True
        self.upload = None
        if mt not in _TYPES:
            self._refuse(src, hale.MAV_MISSION_UNSUPPORTED, mt, f"mission type {mt} not supported")
        elif count == 0:
            if mt == hale.MAV_MISSION_TYPE_FENCE:
                self._refuse(
                    src,
                    hale.MAV_MISSION_DENIED,
                    mt,
                    "the station fence cannot be removed (FENCE_ENABLE 0 turns it off)",
                )
            else:
                self.uploads_accepted += 1
                self._ack(src, hale.MAV_MISSION_ACCEPTED, mt)
        elif mt == hale.MAV_MISSION_TYPE_FENCE and count > 1:
            self._refuse(src, hale.MAV_MISSION_NO_SPACE, mt, "fence: one circle inclusion (the station) only")
        else:
            self.upload = _Upload(src, mt, count)
            self._request(self.upload)
        return True

    def _request(self, up: _Upload) -> None:
        up.asked_wall = self.wall.now()
        self._send(hale.MAVLink_mission_request_int_message(up.src[0], up.src[1], up.seq, up.mission_type))

    def _refuse(self, src: tuple[int, int], result: int, mt: int, why: str) -> None:
        self.uploads_refused += 1
        self.upload = None
        self._ack(src, result, mt)
        self._text(4, f"Mission upload refused: {why}")

    def on_item(self, m: Any, src: tuple[int, int], *, is_int: bool) -> bool:
        mt = int(getattr(m, "mission_type", 0))
        up = self.upload
        if up is None or up.src != src or up.mission_type != mt:
            return False
        if int(m.seq) != up.seq:
            self._request(up)  # out of sequence: dropped, the expected one asked for again
            return True
        if is_int:
            x, y = int(m.x), int(m.y)
        else:  # legacy MISSION_ITEM: degrees as floats
            if not (math.isfinite(m.x) and math.isfinite(m.y) and abs(m.x) <= 90.0 and abs(m.y) <= 180.0):
                self._refuse(src, hale.MAV_MISSION_INVALID_PARAM5_X, mt, "latitude/longitude out of range")
                return True
            x, y = int(round(m.x * 1e7)), int(round(m.y * 1e7))
        item = Item(
            int(m.seq), int(m.frame), int(m.command), (m.param1, m.param2, m.param3, m.param4), x, y, float(m.z)
        )
        if mt != hale.MAV_MISSION_TYPE_FENCE:
            result = check_plan_item(item)
            what = "rally points" if mt == hale.MAV_MISSION_TYPE_RALLY else "mission items"
            self._refuse(
                src,
                result,
                mt,
                f"{what} are not flown (time-tagged plans only)"
                if result == hale.MAV_MISSION_UNSUPPORTED
                else f"frame {item.frame} not supported",
            )
            return True
        result = check_fence_item(item, self.centre_e7)
        if result != hale.MAV_MISSION_ACCEPTED:
            self._refuse(src, result, mt, f"fence item: {_RESULT_TEXT.get(result, result)}")
            return True
        ok, why = self._set_radius(float(item.params[0]))
        if not ok:
            self._refuse(src, hale.MAV_MISSION_INVALID_PARAM1, mt, f"fence radius: {why}")
            return True
        self.upload = None
        self.uploads_accepted += 1
        self._ack(src, hale.MAV_MISSION_ACCEPTED, mt)
        self._text(6, f"Fence: station radius {self._radius():.0f} m")
        return True

    def tick(self) -> None:
        """Ask again for an item not received in time; cancel the upload after the retries."""
        up = self.upload
        if up is None or self.wall.now() - up.asked_wall <= ITEM_TIMEOUT_S:
            return
        if up.retries < MAX_RETRIES:
            up.retries += 1
            self._request(up)
            return
        self.upload = None
        self.uploads_cancelled += 1
        self._ack(up.src, hale.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
        self._text(4, f"Mission upload cancelled: item {up.seq} not received after {MAX_RETRIES} retries")

    # -- clear ------------------------------------------------------------------------------
    def on_clear_all(self, m: Any, src: tuple[int, int]) -> bool:
        mt = int(getattr(m, "mission_type", 0))
        if mt in (hale.MAV_MISSION_TYPE_MISSION, hale.MAV_MISSION_TYPE_RALLY):
            self._ack(src, hale.MAV_MISSION_ACCEPTED, mt)
        elif mt in (hale.MAV_MISSION_TYPE_FENCE, hale.MAV_MISSION_TYPE_ALL):
            self._ack(src, hale.MAV_MISSION_DENIED, mt)
            self._text(4, "The station fence cannot be cleared (FENCE_ENABLE 0 turns it off)")
        else:
            self._ack(src, hale.MAV_MISSION_UNSUPPORTED, mt)
        return True


_RESULT_TEXT = {
    hale.MAV_MISSION_UNSUPPORTED: "only MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION is supported",
    hale.MAV_MISSION_UNSUPPORTED_FRAME: "frame must be global",
    hale.MAV_MISSION_INVALID_PARAM5_X: "centre latitude must be the station centre",
    hale.MAV_MISSION_INVALID_PARAM6_Y: "centre longitude must be the station centre",
}
