"""The codec property tests' shared pieces: the shipped profiles by family, the example
counts, the hypothesis settings, the one-quantum comparison and the float strategies.

How the >= 10,000 cases per run are reached (every @settings is explicit, so no hypothesis
profile can lower it):
    decoder totality, 0-8 byte payloads: 3 families x 2500  = 7500
    decoder totality, 9-64 byte payloads:                      500
    servo encoder fuzz                  :                     1000
    MIT encoder fuzz                    :                     1000
    make_current_command / zero fuzz    :                      400
    servo round trip                    :                      800
    MIT round trip                      : 3 profiles x 300  =  900
    status round trip                   :                      400
    MIT V1 reply round trip             :                      400
    total                                                   = 12900
(max_examples is an upper bound: hypothesis only stops early when a strategy's space is
exhausted, which none of these is.) test_example_budget (tests/test_protocol_fuzz_servo.py,
beside the two servo-only counts) checks the sum.
"""

from __future__ import annotations

import math
import sys

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from qdd_appliance.protocol import MitCommand
from qdd_appliance.protocol.profiles import FirmwareProfile, available_profiles, load_profile

PROFILES: dict[str, FirmwareProfile] = {n: load_profile(n) for n in available_profiles()}
FAMILIES = ("servo", "mit-v1", "mit-v3")
BY_FAMILY: dict[str, list[FirmwareProfile]] = {
    f: [p for p in PROFILES.values() if p.family == f] for f in FAMILIES
}
MIT = BY_FAMILY["mit-v1"] + BY_FAMILY["mit-v3"]

N_DECODE = 2500
N_DECODE_BIG = 500
N_ENCODE = 1000
N_CURRENT_CMD = 400
N_RT_MIT = 300
N_RT_MIT_REPLY = 400

FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Slack for float rounding on top of "one quantum".
EPS = 1e-9

motor_ids = st.integers(0, 255)


def _close(got: float, want: float, q: float) -> bool:
    return abs(got - want) <= q * (1 + EPS) + EPS * max(1.0, abs(want))


def _mit_fields(prof: FirmwareProfile) -> list[tuple[float, float, int]]:
    m = prof.mit
    assert m is not None
    return [(m.p_min, m.p_max, m.p_bits), (m.v_min, m.v_max, m.v_bits),
            (m.kp_min, m.kp_max, m.kp_bits), (m.kd_min, m.kd_max, m.kd_bits),
            (m.t_min, m.t_max, m.t_bits)]


def _as_tuple(c: MitCommand) -> tuple[float, float, float, float, float]:
    return (c.position_rad, c.velocity_rad_s, c.kp, c.kd, c.torque_nm)


# --- floats for the encoder fuzz ---------------------------------------------------------

any_floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, sys.float_info.max, -sys.float_info.max,
                     1e300, -1e300, 5e-324, -0.0, 0.0]),
    st.floats(-1e6, 1e6),
    st.integers(-(2**40), 2**40),
    st.integers(-(10**400), 10**400),  # beyond the float range: EncodeError
)


def _is_finite(x: float) -> bool:
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False
