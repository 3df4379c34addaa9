"""The ground station's link under attack: peer binding, state checks, signing.

Attacks are drawn from seeded generators (:mod:`gcs_planner.testing.flood`)."""

from __future__ import annotations

import os
import random
import stat
import time
from pathlib import Path

import pytest
from helpers import free_udp_port

from gcs_planner.link import StateEnvelope, VehicleLink
from gcs_planner.log.reader import open_recording
from gcs_planner.log.topics import CONFIG_TOPIC, EVENT_TOPIC, STATE_TOPIC, SUMMARY_TOPIC
from gcs_planner.run_settings import RehearsalConfig
from gcs_planner.runs import rehearse as rehearse_mod
from gcs_planner.runs.rehearse import rehearse, signing_key_file
from gcs_planner.testing.flood import LOCKOUT_TIMESTAMP, Flooder, hostile_frames
from sitl_aircraft.dialect import hale
from sitl_aircraft.link import Link

T_US = 1482329710_000000
KEY = bytes(range(32))


def _state(mav, t_us, x=0.0, h=18288.0, V=32.6, E=3e7, boot_ms=1000):
    return mav.hale_state_encode(
        t_us,
        boot_ms,
        x,
        -3000.0,
        h,
        V,
        0.0,
        0.0,
        E,
        0,
        2863,
        -2863,
        0,
        0.5,
        74,
        0.068,
        0.036,
        74,
        0.068,
        0.036,
        15,
        0,
        0,
        0,
        0,
    )


def _heartbeat(mav):
    return mav.heartbeat_encode(
        hale.MAV_TYPE_FIXED_WING, hale.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, hale.MAV_STATE_ACTIVE
    )


def _vehicle(port, key=None, sysid=1):
    return Link(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1, signing_key=key)


def _settle(link, n=20):
    for _ in range(n):
        link.pump(0.01)


def test_spoofed_heartbeats_and_a_second_sender_are_dropped_and_the_uplink_stays_with_the_vehicle(params):
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US))
        link.wait_state(timeout_s=5)
        spoof = _vehicle(port)  # sysid 1 from another port: a second sender on the port
        rng = random.Random(1)
        for k in range(300):
            spoof.send(
                _heartbeat(spoof.mav)
                if rng.random() < 0.5
                else _state(spoof.mav, T_US + (k + 1) * 1_000_000, x=rng.uniform(-500, 500))
            )
        veh.send(_state(veh.mav, T_US + 1_000_000, boot_ms=2000))
        st = link.wait_state(after=T_US * 1e-6 + 1.0, timeout_s=5)
        _settle(link)
        assert st.x == 0.0 and link.state.t == pytest.approx(T_US * 1e-6 + 1.0)
        assert link.link.stats.rx_dropped_foreign == 300 and link.security_stats["rx_dropped_foreign"] == 300
        assert link.link.bound == ("127.0.0.1", veh.local_address[1], 1, 1)
        assert link.link.peer == ("127.0.0.1", veh.local_address[1])  # never the last sender
        link.set_mode("LOITER")
        time.sleep(0.1)
        assert any(r.msg.get_msgId() == hale.MAVLINK_MSG_ID_COMMAND_LONG for r in veh.recv(0.5))
        assert spoof.recv(0.2) == []
        evs = [e for e in link.events() if e.kind == "link" and "dropped" in e.text]  # recorded, rate-limited
        assert evs and evs[-1].data["sender"] == f"127.0.0.1:{spoof.local_address[1]}"
        assert link.refusals()["rx_dropped_foreign"] == 300
        veh.close()
        spoof.close()


def test_signed_link_does_not_bind_to_an_unsigned_spoofer_first(params):
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", signing_key=KEY, envelope=StateEnvelope.of(params)) as link:
        spoof = _vehicle(port)
        for _ in range(50):
            spoof.send(_heartbeat(spoof.mav))
        _settle(link)
        assert link.link.bound is None and link.heartbeat is None
        veh = _vehicle(port, key=KEY)
        veh.send(_heartbeat(veh.mav))
        link.wait_heartbeat(5)
        assert link.link.bound[1] == veh.local_address[1]
        assert link.security_stats["rx_bad_signature"] == 50
        veh.close()
        spoof.close()


@pytest.mark.parametrize(
    "field,value",
    [
        ("x", float("nan")),
        ("h", float("inf")),
        ("E", 1e38),
        ("V", -float("inf")),
        ("x", 1e38),
        ("h", 1e38),
        ("V", 1e38),
        ("E", float("nan")),
    ],
)
def test_nan_inf_and_1e38_states_never_reach_the_planner(params, field, value):
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US))
        first = link.wait_state(timeout_s=5)
        veh.send(_state(veh.mav, T_US + 1_000_000, boot_ms=2000, **{field: value}))
        _settle(link)
        assert link.state is first and link.states_rejected == 1 and link.max_radius < 4000
        assert link.state_at(T_US * 1e-6 + 1.0) is None
        veh.close()


def test_envelope_and_reach_of_the_aircraft(params):
    env = StateEnvelope.of(params)
    assert env.h_hi == params.limits.h_max + StateEnvelope.H_MARGIN
    assert env.r_max == StateEnvelope.RADIUS_FACTOR * params.limits.station_radius_hard
    assert env.e_hi == pytest.approx((1 + StateEnvelope.E_MARGIN) * params.battery.capacity)


def test_a_jump_no_aircraft_can_make_is_rejected_not_a_restart(params):
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US, boot_ms=1000))
        link.wait_state(timeout_s=5)
        veh.send(_state(veh.mav, T_US + 1_000_000, x=25000.0, boot_ms=2000))  # 25 km in 1 s (inside 10 hard radii)
        veh.send(_state(veh.mav, T_US + 2_000_000, E=9e7, boot_ms=3000))  # +60 MJ in 2 s
        veh.send(_state(veh.mav, T_US + 3_000_000, x=30.0, boot_ms=4000))  # a real step
        st = link.wait_state(after=T_US * 1e-6 + 3.0, timeout_s=5)
        assert st.x == 30.0 and link.state_jumps == 2 and link.restarts == 0 and link.discontinuities == 0
        veh.send(
            _state(veh.mav, T_US + 4_000_000, x=500.0, boot_ms=100)
        )  # boot time back: the (bound) vehicle restarted
        link.wait_state(after=T_US * 1e-6 + 4.0, timeout_s=5)
        assert link.restarts == 1
        veh.close()


def test_garbage_is_counted_and_the_vehicle_still_gets_through(params):
    port = free_udp_port()
    rng = random.Random(5)
    with VehicleLink(f"udpin:127.0.0.1:{port}", envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port)
        veh.send(_heartbeat(veh.mav))
        for _ in range(500):
            veh.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        veh.send(_state(veh.mav, T_US))
        link.wait_state(timeout_s=5)
        assert link.link.stats.rx_bad > 400 and link.handler_errors == 0 and link.link.stats.rx_parser_bugs == 0
        veh.close()


def _forged(key, ts, sysid=1, compid=1):
    m = hale.MAVLink(None, sysid, compid)
    m.signing.secret_key, m.signing.sign_outgoing, m.signing.timestamp, m.signing.link_id = key, True, ts, 0
    return m


def test_pymavlinks_own_check_is_locked_out_by_one_forged_frame():
    """Why the link checks signatures itself: pymavlink stores the stream timestamp before it
    checks the signature."""
    rx = hale.MAVLink(None, 255, 190)
    rx.signing.secret_key = KEY
    rx.robust_parsing = True
    real = _forged(KEY, 1000)
    bad = _forged(bytes(32), LOCKOUT_TIMESTAMP)
    rx.parse_buffer(_heartbeat(bad).pack(bad))
    got = rx.parse_buffer(_heartbeat(real).pack(real))
    assert got and got[0].get_type() == "BAD_DATA"


@pytest.mark.parametrize("end", ["vehicle", "ground station"])
def test_a_wrong_signature_with_timestamp_2_48_minus_10_locks_nobody_out(end, params):
    """The lockout: one frame with a wrong signature and timestamp 2^48 - 10 on the real
    sender's stream (same link id, sysid, compid); the real, correctly signed sender still gets
    through, on both ends."""
    rng = random.Random(48)
    if end == "vehicle":  # the vehicle's link receives the ground station's stream
        gport = free_udp_port()
        with Link(f"udpin:127.0.0.1:{gport}", source_system=255, source_component=190, signing_key=KEY) as gcs_sock:
            veh = _vehicle(gport, key=KEY)
            veh.send(_heartbeat(veh.mav))  # teach the ground station socket the vehicle's port
            gcs_sock.recv(1.0)
            attacker = Link(f"udpout:127.0.0.1:{veh.local_address[1]}", source_system=255, source_component=190)
            for _ in range(20):
                forged = _forged(
                    bytes(rng.randrange(256) for _ in range(32)), LOCKOUT_TIMESTAMP - rng.randrange(5), 255, 190
                )
                attacker.send_raw(bytes(forged.heartbeat_encode(hale.MAV_TYPE_GCS, 0, 0, 0, 4).pack(forged)))
            time.sleep(0.05)
            assert veh.recv(0.2) == [] and veh.stats.rx_bad_signature == 20
            gcs_sock.send(gcs_sock.mav.heartbeat_encode(hale.MAV_TYPE_GCS, 0, 0, 0, 4))
            got = veh.recv(1.0)
            assert [r.msg.get_type() for r in got] == ["HEARTBEAT"] and got[0].signed
            attacker.close()
            veh.close()
        return
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", signing_key=KEY, envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port, key=KEY)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US))
        link.wait_state(timeout_s=5)
        attacker = _vehicle(port)
        for k in range(20):
            forged = _forged(bytes(rng.randrange(256) for _ in range(32)), LOCKOUT_TIMESTAMP - k)
            attacker.send_raw(bytes(_state(forged, T_US + 1_000_000, x=100.0, boot_ms=2000).pack(forged)))
        veh.send(_state(veh.mav, T_US + 2_000_000, boot_ms=3000))
        st = link.wait_state(after=T_US * 1e-6 + 2.0, timeout_s=5)
        assert st.x == 0.0 and link.security_stats["rx_bad_signature"] == 20
        attacker.close()
        veh.close()


def test_seeded_hostile_frames_change_nothing(params):
    """The flood generator's frames (spoofed heartbeats, absurd states, forged acks, forged
    signatures, garbage) against a signed link bound to its vehicle."""
    port = free_udp_port()
    with VehicleLink(f"udpin:127.0.0.1:{port}", signing_key=KEY, envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port, key=KEY)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US))
        first = link.wait_state(timeout_s=5)
        with Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1) as bad:
            for f in hostile_frames(random.Random(3), 2000):
                bad.send_raw(f)
                if bad.stats.tx_frames % 200 == 0:
                    link.pump(0.0)
            time.sleep(0.05)
            _settle(link)
        assert link.state is first and link.n_states == 1 and not link._acks and link.heartbeat.custom_mode == 15
        veh.send(_state(veh.mav, T_US + 1_000_000, boot_ms=2000))
        assert link.wait_state(after=T_US * 1e-6 + 1.0, timeout_s=5).x == 0.0
        veh.close()


@pytest.mark.skipif(not Path("/proc/sys/net/core/rmem_max").exists(), reason="Linux's limit")
def test_a_links_receive_buffer_is_as_big_as_the_kernel_allows():
    """Each UDP link asks for :data:`~sitl_aircraft.link.RCVBUF_BYTES` (8 MiB): the kernel gives
    twice the request, capped by net.core.rmem_max, so a flood has seconds of room, not 0.8 s."""
    from sitl_aircraft.link import RCVBUF_BYTES

    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    with Link(f"udpin:127.0.0.1:{free_udp_port()}", source_system=255, source_component=190) as link:
        assert link.receive_buffer == 2 * min(RCVBUF_BYTES, rmem_max)
    assert RCVBUF_BYTES >= 8 << 20


def test_a_link_opened_minutes_before_its_peer_is_heard(params):
    """The signing timestamp follows the wall clock: a vehicle started two minutes after the
    ground station opened its link (whose first timestamp was that of its opening: here given
    as two minutes ago) accepts its frames; a peer refuses a new stream more than a minute
    behind its own time, and that is what a first ``rehearse --compile`` hit."""
    from sitl_aircraft.link import signing_timestamp_now

    port = free_udp_port()
    with Link(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1, signing_key=KEY) as vehicle:
        gcs = Link(
            f"udpout:127.0.0.1:{port}",
            source_system=255,
            source_component=190,
            signing_key=KEY,
            signing_timestamp=signing_timestamp_now() - 120 * 100_000,
        )
        try:
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0))
            got = []
            for _ in range(20):
                got += [r for r in vehicle.recv(timeout=0.05) if r.msg is not None]
                if got:
                    break
        finally:
            gcs.close()
        assert [r.msg.get_type() for r in got] == ["HEARTBEAT"] and vehicle.stats.rx_bad_signature == 0


def test_a_signed_link_hands_on_undecoded_only_frames_whose_signature_verifies():
    """``decode_ids`` with signing: a correctly signed ATTITUDE is recorded undecoded
    (``rx_passed``); the same frame replayed, one signed with another key and an unsigned one
    go to the parser, which refuses and counts them; none of them reaches ``on_frame``."""
    import socket

    seen: list[bytes] = []
    port = free_udp_port()
    with Link(
        f"udpin:127.0.0.1:{port}",
        source_system=255,
        source_component=190,
        signing_key=KEY,
        decode_ids={hale.MAVLINK_MSG_ID_HEARTBEAT},
        on_frame=lambda d, raw, w: seen.append(raw),
    ) as rx:
        good, wrong, plain = _vehicle(port, KEY), _vehicle(port, bytes(32)), _vehicle(port)
        att = good.mav.attitude_encode(1000, 0.1, 0.02, 1.5, 0.0, 0.0, 0.01)
        raw = good.send(att)
        wrong.send(wrong.mav.attitude_encode(1001, 0.1, 0.02, 1.5, 0.0, 0.0, 0.01))
        plain.send(plain.mav.attitude_encode(1002, 0.1, 0.02, 1.5, 0.0, 0.0, 0.01))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(raw, ("127.0.0.1", port))  # a replay: the same timestamp again
        time.sleep(0.1)
        for _ in range(5):
            rx.recv(timeout=0.02)
        st = rx.stats
        for link in (good, wrong, plain):
            link.close()
    assert seen == [raw]
    assert st.rx_passed == 1 and st.rx_unsigned == 1 and st.rx_bad_signature == 2


def test_signing_key_file_is_private_and_removed():
    with signing_key_file() as (key, path):
        assert len(key) == 32 and path.read_bytes() == key
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
        assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert not path.exists() and not path.parent.exists()
    with signing_key_file() as (other, _):
        assert other != key  # fresh per run


@pytest.mark.slow
def test_a_rehearsal_removes_its_key_file_once_the_vehicle_has_it(tmp_path, monkeypatch):
    """The key file is gone by the time the loop flies (the vehicle signed its heartbeat with
    it, so it has read it): a run killed later (kill -9) leaves no key on disk."""
    paths: list = []
    real_file, real_loop = rehearse_mod.signing_key_file, rehearse_mod._loop

    def capture():
        cm = real_file()

        class Ctx:
            def __enter__(self):
                k, p = cm.__enter__()
                paths.append(p)
                return k, p

            def __exit__(self, *exc):
                return cm.__exit__(*exc)

        return Ctx()

    there: list[bool] = []

    def loop(*args, **kwargs):
        there.append(paths[0].exists())
        return real_loop(*args, **kwargs)

    monkeypatch.setattr(rehearse_mod, "signing_key_file", capture)
    monkeypatch.setattr(rehearse_mod, "_loop", loop)
    s = rehearse(RehearsalConfig(planner="orbit", hours=0.02, out_dir=tmp_path, progress=False))
    assert there == [False] and s["n_failed"] == 0
    assert not paths[0].parent.exists()
    states = list(open_recording(s["mcap"]).iter_messages([STATE_TOPIC]))
    assert len(states) > 60  # the signed link flew on without the file


#: The flooded rehearsal's length: seven NMPC plans.  The 2 h rehearsal under 10^5 frames in
#: 7 s from a process of its own is benchmarks/bench_flood.py's.
FLOOD_HOURS = 0.15
#: Frames the flooder may send (drawn before it starts: 1.3 s of CPU a 10^5): 50 s at 3000 a
#: second, more than the run takes; stopped at its end.
FLOOD_FRAMES = 150_000


def _flooded_rehearsal(tmp_path, monkeypatch, name, flood_n):
    keys: list[bytes] = []
    real_file = rehearse_mod.signing_key_file

    def capture():
        cm = real_file()
        k, p = cm.__enter__()
        keys.append(k)

        class Ctx:
            def __enter__(self):
                return k, p

            def __exit__(self, *exc):
                return cm.__exit__(*exc)

        return Ctx()

    port = free_udp_port()
    monkeypatch.setattr(rehearse_mod, "LISTEN_PORT", port)
    monkeypatch.setattr(rehearse_mod, "signing_key_file", capture)
    flooder = Flooder(port, n=flood_n, rate=3000.0, seed=11) if flood_n else None
    if flooder is not None:
        flooder.start()
    try:
        s = rehearse(RehearsalConfig(planner="nmpc", hours=FLOOD_HOURS, out_dir=tmp_path / name, progress=False))
    finally:
        if flooder is not None:
            flooder.stop()
            flooder.join(5)
    return s, keys[0], flooder


def _recorded(path: str) -> tuple[set[float], dict]:
    """The distinct vehicle times of the recorded states (a lockstep vehicle holding for a late
    plan repeats its state once a wall second) and the last ``link`` event with the counters."""
    rec = open_recording(path)
    times = {m.json()["t"] for m in rec.iter_messages([STATE_TOPIC])}
    last: dict = {}
    for m in rec.iter_messages([EVENT_TOPIC]):
        ev = m.json()
        if ev.get("kind") == "link" and "rx_dropped_foreign" in ev.get("data", {}):
            last = ev
    return times, last


@pytest.mark.slow  # about 15 s: two 0.15 h NMPC rehearsals in this process
def test_a_flooded_nmpc_rehearsal_flies_like_an_undisturbed_one(tmp_path, monkeypatch):
    """Hostile frames (the flood generator's) at a signed lockstep NMPC rehearsal's port all
    through the run: the same flight as undisturbed (the same E_end to the last digit, every
    state of the undisturbed run recorded), a fresh key never written to the recording, and the
    summary's counters those of the recording's last ``link`` event, which names the sender."""
    calm, calm_key, _ = _flooded_rehearsal(tmp_path, monkeypatch, "calm", 0)
    s, key, flooder = _flooded_rehearsal(tmp_path, monkeypatch, "flood", FLOOD_FRAMES)
    # the flood went on through the whole run (it starts before the ground station listens and
    # stops when the run has ended), at least at half its 3000 frames/s
    assert flooder.sent >= min(FLOOD_FRAMES, 0.5 * 3000.0 * s["wall_s"]), (flooder.sent, s["wall_s"])
    assert s["signing"] and calm["signing"] and key != calm_key
    assert s["n_unrecovered"] == 0 and s["hours"] == pytest.approx(FLOOD_HOURS)
    assert s["E_end_MJ"] == calm["E_end_MJ"]
    assert s["max_radius_m"] < 3400
    assert s["rx_dropped_foreign"] + s["rx_bad_signature"] > 5000
    rec = open_recording(s["mcap"])
    cfg = next(iter(rec.iter_messages([CONFIG_TOPIC]))).json()
    assert cfg["rehearsal"]["signing"] is True
    assert key not in open(s["mcap"], "rb").read() and key.hex() not in open(s["mcap"], "rb").read().decode("latin-1")
    assert all(abs(m.json()["x"]) < 4000 for m in rec.iter_messages([STATE_TOPIC]))
    summary = next(iter(rec.iter_messages([SUMMARY_TOPIC]))).json()
    assert summary["rx_dropped_foreign"] == s["rx_dropped_foreign"]
    calm_times, _ = _recorded(calm["mcap"])
    flood_times, last = _recorded(s["mcap"])
    assert calm_times <= flood_times  # every state of the undisturbed flight recorded
    ev = last["data"]
    assert (ev["rx_dropped_foreign"], ev["rx_bad_signature"]) == (s["rx_dropped_foreign"], s["rx_bad_signature"])
    assert ev["sender"].startswith("127.0.0.1:")


@pytest.mark.parametrize("key", [KEY, None], ids=["signed", "unsigned"])
def test_a_flood_is_dropped_before_parsing_and_costs_the_vehicle_no_frame(params, key):
    """Hostile datagrams from another port in bursts of 1000 (10^5 in all, the flood
    generator's), a vehicle state after each burst, one drain of the loop's size
    (``pump(max_frames=DRAIN_BATCH)``) per burst: every state arrives, each in the drain after
    its burst, and the summary's counters are the last event's, naming the sender."""
    from gcs_planner.loop import DRAIN_BATCH

    port = free_udp_port()
    frames = hostile_frames(random.Random(27), 1000)
    with VehicleLink(f"udpin:127.0.0.1:{port}", signing_key=key, envelope=StateEnvelope.of(params)) as link:
        veh = _vehicle(port, key=key)
        veh.send(_heartbeat(veh.mav))
        veh.send(_state(veh.mav, T_US))
        link.wait_state(timeout_s=5)
        with Link(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1) as bad:
            tic = time.process_time()
            for k in range(1, 101):
                for f in frames:
                    bad.send_raw(f)
                veh.send(_state(veh.mav, T_US + k * 1_000_000, boot_ms=1000 + 1000 * k))
                time.sleep(0.002)
                link.pump(max_frames=DRAIN_BATCH)
                assert link.state.t == pytest.approx(T_US * 1e-6 + k, abs=1e-3), k  # this burst's state is through
            cpu = time.process_time() - tic
            sender = f"127.0.0.1:{bad.local_address[1]}"
        assert link.n_states == 101 and link.state_jumps == link.states_rejected == 0
        s = link.refusals()
        assert s["rx_dropped_foreign"] + s["rx_bad_signature"] == 100_000
        ev = [e for e in link.events() if e.kind == "link" and "dropped" in e.text][-1]
        assert ev.data["sender"] == sender
        assert (ev.data["rx_dropped_foreign"], ev.data["rx_bad_signature"]) == (
            s["rx_dropped_foreign"],
            s["rx_bad_signature"],
        )
        assert link.link.stats.rx_screened == 100_000  # none reached the parser
        assert cpu < 3.0, cpu  # sending and dropping 10^5 datagrams (some 20 us each sent, 1 us dropped)
        veh.close()
