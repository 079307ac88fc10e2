"""Golden-byte tests of MIT mode: V1 special and command frames, the V3 command, the V1 reply.

Expected bytes by hand from the notes, not by the codec (see tests/goldenhelp.py).
"""

from __future__ import annotations

import math

import pytest

from qdd_appliance import protocol
from qdd_appliance.errors import EncodeError, ProtocolError
from qdd_appliance.protocol import CanFrame, MitCommand, MitSpecial, MotorStatus
from qdd_appliance.protocol.profiles import FirmwareProfile, load_profile

from .goldenhelp import MIT_V1, MIT_V3, MOTOR, SERVO_PROFILES, h

# --- MIT V1 special frames --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("which", "last"), [(MitSpecial.ENTER, 0xFC), (MitSpecial.EXIT, 0xFD),
                        (MitSpecial.SET_ZERO, 0xFE)],
)
def test_mit_v1_special_frames(which: MitSpecial, last: int) -> None:
    f = protocol.make_special(MIT_V1, MOTOR, which)
    assert f == CanFrame(MOTOR, b"\xff" * 7 + bytes([last]), False)
    assert f.data == h("FF FF FF FF FF FF FF") + bytes([last])
    assert protocol.decode_command(MIT_V1, f) is which


def test_mit_v1_special_frame_other_motor_id() -> None:
    assert protocol.make_special(MIT_V1, 1, MitSpecial.ENTER).arbitration_id == 0x001


@pytest.mark.parametrize("which", list(MitSpecial))
@pytest.mark.parametrize("profile", [MIT_V3, *SERVO_PROFILES], ids=lambda p: p.name)
def test_special_frames_refused_off_mit_v1(profile: FirmwareProfile, which: MitSpecial) -> None:
    with pytest.raises(EncodeError):
        protocol.make_special(profile, MOTOR, which)


# --- MIT V1 command frames, hand-computed -----------------------------------------------------
# float_to_uint(x, lo, hi, bits) = trunc((clamp(x) - lo) * (2^bits - 1) / (hi - lo))
# ak60-6-mit-v1: P +/-12.5 (16 bit), V +/-45, Kp 0..500, Kd 0..5, T +/-15 (12 bit)
# Layout: D0 p[15:8] D1 p[7:0] D2 v[11:4] D3 v[3:0]<<4|kp[11:8] D4 kp[7:0]
#         D5 kd[11:4] D6 kd[3:0]<<4|t[11:8] D7 t[7:0]


def test_mit_v1_all_zero() -> None:
    # p  = trunc(12.5 * 65535 / 25)  = trunc(32767.5) = 32767 = 0x7FFF
    # v  = trunc(45 * 4095 / 90)     = trunc(2047.5)  = 2047  = 0x7FF
    # kp = kd = 0;  t = trunc(15 * 4095 / 30) = 2047 = 0x7FF
    # D = 7F FF | 7F | F0 (0xF<<4 | 0x0) | 00 | 00 | 07 (0x0<<4 | 0x7) | FF
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    assert f == CanFrame(MOTOR, h("7F FF 7F F0 00 00 07 FF"), False)


def test_mit_v1_nontrivial() -> None:
    # p = 1.0:    trunc(13.5 * 65535 / 25)  = trunc(35388.9)  = 35388 = 0x8A3C
    #             (rounding would give 35389: this checks truncation)
    # v = 10.0:   trunc(55 * 4095 / 90)     = trunc(2502.5)   = 2502  = 0x9C6
    # kp = 100:   trunc(100 * 4095 / 500)   = 819             = 0x333
    # kd = 1.0:   trunc(1 * 4095 / 5)       = 819             = 0x333
    # t = -2.5:   trunc(12.5 * 4095 / 30)   = trunc(1706.25)  = 1706  = 0x6AA
    # D0 8A D1 3C D2 9C D3 (6<<4)|3 = 63 D4 33 D5 33 D6 (3<<4)|6 = 36 D7 AA
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(1.0, 10.0, 100.0, 1.0, -2.5))
    assert f == CanFrame(MOTOR, h("8A 3C 9C 63 33 33 36 AA"), False)


def test_mit_v1_nontrivial_decodes_back() -> None:
    got = protocol.decode_command(MIT_V1, CanFrame(MOTOR, h("8A 3C 9C 63 33 33 36 AA"), False))
    assert isinstance(got, MitCommand)
    # uint_to_float(n) = n * (hi - lo) / (2^bits - 1) + lo
    assert got.position_rad == pytest.approx(35388 * 25 / 65535 - 12.5)
    assert got.velocity_rad_s == pytest.approx(2502 * 90 / 4095 - 45)
    assert got.kp == pytest.approx(819 * 500 / 4095)
    assert got.kd == pytest.approx(819 * 5 / 4095)
    assert got.torque_nm == pytest.approx(1706 * 30 / 4095 - 15)


def test_mit_v1_ak80_9_ranges() -> None:
    # ak80-9-mit-v1: V +/-50, T +/-18.  v = 25: trunc(75 * 4095 / 100) = trunc(3071.25) = 3071
    # = 0xBFF; t = 9: trunc(27 * 4095 / 36) = trunc(3071.25) = 0xBFF; p = 0 -> 0x7FFF;
    # kp = 500 -> 0xFFF, kd = 5 -> 0xFFF.
    # D0 7F D1 FF D2 BF D3 (F<<4)|F = FF D4 FF D5 FF D6 (F<<4)|B = FB D7 FF
    prof = load_profile("ak80-9-mit-v1")
    f = protocol.make_mit(prof, 1, MitCommand(0.0, 25.0, 500.0, 5.0, 9.0))
    assert f == CanFrame(0x001, h("7F FF BF FF FF FF FB FF"), False)


def test_mit_torque_clamps() -> None:
    # beyond t_max packs to 0xFFF, below t_min to 0 (never wrapped)
    hi = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 100.0))
    lo = protocol.make_mit(MIT_V1, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, -100.0))
    assert ((hi.data[6] & 0xF) << 8) | hi.data[7] == 0xFFF
    assert ((lo.data[6] & 0xF) << 8) | lo.data[7] == 0
    assert hi.data == h("7F FF 7F F0 00 00 0F FF")
    assert lo.data == h("7F FF 7F F0 00 00 00 00")
    # the V3 layout puts T in the same place
    hi3 = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 1e9))
    lo3 = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, -1e9))
    assert ((hi3.data[6] & 0xF) << 8) | hi3.data[7] == 0xFFF
    assert ((lo3.data[6] & 0xF) << 8) | lo3.data[7] == 0


def test_mit_all_fields_clamp() -> None:
    # everything above max: p 0xFFFF, v kp kd t 0xFFF; everything below min: all 0
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(99.0, 999.0, 1e4, 99.0, 99.0))
    assert f.data == h("FF FF FF FF FF FF FF FF")
    f = protocol.make_mit(MIT_V1, MOTOR, MitCommand(-99.0, -999.0, -1.0, -1.0, -99.0))
    assert f.data == h("00 00 00 00 00 00 00 00")


# --- MIT V3 command frame, hand-computed ------------------------------------------------------


def test_mit_v3_nontrivial() -> None:
    # ak60-6-mit-v3: P +/-12.56, V +/-60, Kp 0..500, Kd 0..5, T +/-12; id (8 << 8) | 0x68
    # kp = 50:    trunc(50 * 4095 / 500)          = trunc(409.5)     = 409   = 0x199
    # kd = 0.5:   trunc(0.5 * 4095 / 5)           = trunc(409.5)     = 409   = 0x199
    # p = -3.14:  trunc(9.42 * 65535 / 25.12)     = trunc(24575.625) = 24575 = 0x5FFF
    # v = 20:     trunc(80 * 4095 / 120)          = 2730             = 0xAAA
    # t = 6:      trunc(18 * 4095 / 24)           = trunc(3071.25)   = 3071  = 0xBFF
    # Layout Kp Kd P V T:
    # D0 kp[11:4]=19 D1 kp[3:0]<<4|kd[11:8] = 91 D2 kd[7:0] = 99 D3 5F D4 FF
    # D5 v[11:4] = AA D6 v[3:0]<<4|t[11:8] = AB D7 t[7:0] = FF
    f = protocol.make_mit(MIT_V3, MOTOR, MitCommand(-3.14, 20.0, 50.0, 0.5, 6.0))
    assert f == CanFrame(0x868, h("19 91 99 5F FF AA AB FF"), True)
    got = protocol.decode_command(MIT_V3, f)
    assert isinstance(got, MitCommand)
    assert got.kp == pytest.approx(409 * 500 / 4095)
    assert got.kd == pytest.approx(409 * 5 / 4095)
    assert got.position_rad == pytest.approx(24575 * 25.12 / 65535 - 12.56)
    assert got.velocity_rad_s == pytest.approx(2730 * 120 / 4095 - 60)
    assert got.torque_nm == pytest.approx(3071 * 24 / 4095 - 12)


def test_mit_v3_all_zero() -> None:
    # kp = kd = 0; p = trunc(12.56 * 65535 / 25.12) = trunc(32767.5) = 0x7FFF;
    # v = trunc(60 * 4095 / 120) = 2047 = 0x7FF; t = trunc(12 * 4095 / 24) = 0x7FF
    # D = 00 | 00 | 00 | 7F FF | 7F | F7 (0xF<<4 | 0x7) | FF
    f = protocol.make_mit(MIT_V3, MOTOR, MitCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    assert f == CanFrame(0x868, h("00 00 00 7F FF 7F F7 FF"), True)


def test_mit_v3_decode_refuses_standard_id() -> None:
    with pytest.raises(ProtocolError):
        protocol.decode_command(MIT_V3, CanFrame(0x068, h("00 00 00 7F FF 7F F7 FF"), False))


# --- MIT V1 reply -----------------------------------------------------------------------------


def test_mit_v1_reply_decode() -> None:
    # D0 driver id 0x01; p = 0x8A3C = 35388; v = 0x9C6 = 2502; effort i = 0x6AA = 1706;
    # D6 temperature 40 (raw); D7 error 0.
    # D3 = v[11:4] = 9C, D4 = v[3:0]<<4 | i[11:8] = 66, D5 = i[7:0] = AA
    st = protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 8A 3C 9C 66 AA 28 00"), False))
    assert st.motor_id == 1
    assert st.position_rad == pytest.approx(35388 * 25 / 65535 - 12.5)
    assert st.velocity_rad_s == pytest.approx(2502 * 90 / 4095 - 45)
    # reply_effort = "torque" over [-15, 15]: torque 1706 * 30 / 4095 - 15 = -2.5018 Nm,
    # current = torque / (K_t * gear) = torque / (0.078 * 6)
    torque = 1706 * 30 / 4095 - 15
    assert st.current_a == pytest.approx(torque / (0.078 * 6))
    assert st.temperature_c == 40.0
    assert st.error_code == 0


def test_mit_v1_reply_six_bytes() -> None:
    st = protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 7F FF 7F F7 FF"), False))
    assert st.position_rad == pytest.approx(32767 * 25 / 65535 - 12.5)
    assert st.velocity_rad_s == pytest.approx(2047 * 90 / 4095 - 45)
    assert st.current_a == pytest.approx((2047 * 30 / 4095 - 15) / 0.468)
    assert math.isnan(st.temperature_c)
    assert st.error_code == 0


def test_mit_v1_reply_encode() -> None:
    torque = 1706 * 30 / 4095 - 15
    status = MotorStatus(1, 35388 * 25 / 65535 - 12.5, 2502 * 90 / 4095 - 45,
                         torque / 0.468, 40.0, 0)
    f = protocol.encode_reply(MIT_V1, status)
    assert not f.is_extended
    assert f.arbitration_id == 0x000
    # the codes are exact (uint_to_float of a code); truncation may land one below
    p = (f.data[1] << 8) | f.data[2]
    v = (f.data[3] << 4) | (f.data[4] >> 4)
    i = ((f.data[4] & 0xF) << 8) | f.data[5]
    assert f.data[0] == 1
    assert p in (35387, 35388)
    assert v in (2501, 2502)
    assert i in (1705, 1706)
    assert f.data[6:] == h("28 00")


def test_mit_v1_reply_refuses_extended() -> None:
    with pytest.raises(ProtocolError):
        protocol.decode_reply(MIT_V1, CanFrame(0x000, h("01 8A 3C 9C 66 AA 28 00"), True))
