"""The MAVLink 2 frame tests' helpers: keys, a fake clock, codec pairs, a sample of each message."""

from __future__ import annotations

import math
import struct

from qdd_appliance.link import builders, frames, texts
from qdd_appliance.link.dialect import qdd
from qdd_appliance.link.frames import LinkCounters, MavCodec, SigningConfig

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
T0 = 1_765_000_000.0  # a Unix time in December 2025


class FakeClock:
    def __init__(self, t: float = T0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def signed_pair(clock: FakeClock, *, link_id: int = 0,
                key: bytes = KEY) -> tuple[MavCodec, MavCodec]:
    """(appliance, operator) codecs sharing a key and a clock."""
    app = MavCodec(1, 25, signing=SigningConfig(key, link_id=link_id), clock=clock)
    op = MavCodec(255, 190, signing=SigningConfig(KEY), clock=clock)
    return app, op


def counts(c: LinkCounters, **expected: int) -> None:
    """Every counter named is as given, every other rejection counter is zero."""
    rejections = {"truncated", "bad_flags", "bad_crc", "unknown", "malformed", "unsigned",
                  "bad_signature", "too_old", "replayed"}
    for name in rejections | set(expected):
        assert getattr(c, name) == expected.get(name, 0), name


def fix_crc(frame: bytearray) -> bytearray:
    """Recompute the CRC after tampering with a frame, as an attacker can."""
    plen = frame[1]
    msgid = frame[7] | frame[8] << 8 | frame[9] << 16
    crc = qdd.x25crc(bytes(frame[1:10 + plen]) + bytes((qdd.mavlink_map[msgid].crc_extra,)))
    frame[10 + plen:12 + plen] = struct.pack("<H", crc.crc)
    return frame


# -- one sample of every QDD message ------------------------------------------------------

def _samples() -> dict[str, qdd.MAVLink_message]:
    return {
        "QDD_PROBE_STATE": qdd.MAVLink_qdd_probe_state_message(
            frames.boot_us(12.345678), 5.0, 5.25, 0.125, math.nan, 41.5, -3.25, 0.01,
            0.234, 0.25, 31.5, qdd.QDD_STATE_IN_CONTACT,
            qdd.QDD_FAULT_TEMP_DERATE | qdd.QDD_FAULT_FT_DROPOUT, 999.5, 60,
            active_limit=qdd.QDD_LIMIT_PUSH_CAP, profile_id=4242, profile_segment=2,
            profile_time=0.375),
        "QDD_LOOP_STATS": qdd.MAVLink_qdd_loop_stats_message(
            frames.boot_ms(12.5), 989.0, 60, 12.5, 88.0, 410.0, 95.0, 180.0, 2000.0, 23.5, 7),
        "QDD_HIGH_LATENCY": builders.high_latency(
            3600.0, state=qdd.QDD_STATE_FAULT, fault_flags=qdd.QDD_FAULT_ESTOP,
            force_setpoint=5.0, force_mean=4.87, force_max=6.5, position_mm=41.942,
            temperature_c=36.4, events=3, last_event_seq=17,
            last_command=qdd.MAV_CMD_QDD_ESTOP, last_command_id=42,
            last_command_result=qdd.MAV_RESULT_ACCEPTED),
        "QDD_EVENT": builders.event(
            7.25, 17, from_state=qdd.QDD_STATE_IN_CONTACT, to_state=qdd.QDD_STATE_FAULT,
            fault_flags=qdd.QDD_FAULT_FORCE_LIMIT, cause=qdd.QDD_EVENT_CAUSE_FAULT,
            text="force 21.3 N > limit 20 N", value=21.3, force=21.3, position=40.0),
        "QDD_CENTRING_REQUEST": qdd.MAVLink_qdd_centring_request_message(
            frames.boot_ms(12.5), 3, -0.0125, 2, math.nan, 0.052),
        "QDD_FORCE_PROFILE_ITEM": qdd.MAVLink_qdd_force_profile_item_message(
            1, 25, 4242, 2, 4, qdd.QDD_PROFILE_ITEM_BREATHING, 7.0, 180.0, 90.0, 16.5),
    }


def _fields(msg: qdd.MAVLink_message) -> dict[str, object]:
    out: dict[str, object] = {}
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        if isinstance(v, float):
            v = "nan" if math.isnan(v) else f32(v)
        out[name] = v
    return out



def _frame(codec: MavCodec | None = None) -> bytes:
    return (codec or MavCodec(1, 25)).pack(texts.statustext(6, "a frame"))
