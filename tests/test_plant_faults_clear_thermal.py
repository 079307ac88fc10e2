"""The plant's FaultHooks.clear() and its thermal protection, through the bus and the real
driver, in lockstep (1 ms ticks; the bench fixture: tests/faultshelp.py).
"""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from qdd_appliance.errors import MotorFault
from qdd_appliance.plant.faults import FaultHooks

from .faultshelp import make_bench_fixture  # noqa: F401 (the make_bench fixture)
from .plantbench import FREE_MID, MakeBench

# --- clear -----------------------------------------------------------------------------------


def test_clear_restores_a_healthy_plant(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    f = b.faults
    f.drop_rx_fraction = 0.9
    f.drop_tx_fraction = 0.9
    f.reply_delay_s = 0.1
    f.silent = True
    f.silent_obeys = False
    f.error_code = 5
    f.encoder_offset_rad = 1.0
    f.encoder_glitch_frames = 10
    f.encoder_glitch_rad = 0.3
    f.ft_dropout = True
    f.ft_spike_n = 9.0
    f.ft_spike_samples = 10
    f.ft_nan_samples = 10
    f.freeze_status = True
    f.ft_gain = 0.0
    f.board_heat_c_per_s = 5.0
    f.status_temperature_c = -128.0
    f.status_current_a = 327.0
    f.status_velocity_rad_s = 8.0
    f.no_command_timeout = True
    changed = {fl.name for fl in fields(FaultHooks)
               if getattr(f, fl.name) != getattr(FaultHooks(), fl.name)}
    assert changed == {fl.name for fl in fields(FaultHooks)}  # every hook was set
    b.run(100, 1.0)
    assert b.statuses == [] and b.forces == []
    f.clear()
    assert f == FaultHooks()
    assert b.plant.faults is f  # cleared in place: the plant sees it
    b.run(200, 1.0)
    assert b.plant.state.current_a == pytest.approx(1.0, abs=1e-3)
    st = b.motor.check(0.005)
    assert st.error_code == 0
    assert st.position_rad == pytest.approx(b.true_position_rad, abs=0.01)
    assert len(b.statuses) >= 195
    assert len(b.forces) >= 15 and all(math.isfinite(s.force_n) for s in b.forces)


# --- thermal protection ----------------------------------------------------------------------


def test_over_temperature_trips_and_cuts_current(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID, board_thermal_capacity_j_per_k=0.05,
                   winding_thermal_capacity_j_per_k=0.05)
    tripped_at = None
    for k in range(1500):
        b.tick(8.0)
        st = b.motor.last_status
        if st is not None and st.error_code:
            tripped_at = k
            break
    assert tripped_at is not None, "no over-temperature reported"
    assert tripped_at > 50  # it took heating, not an instant fault
    st = b.motor.last_status
    assert st is not None
    assert b.profile.error_name(st.error_code) == "over-temperature"
    assert b.plant.state.winding_c > 95.0
    with pytest.raises(MotorFault) as err:
        b.motor.check(0.05)
    assert err.value.error_code == st.error_code
    b.run(3, 8.0)
    assert abs(b.plant.state.current_a) < 0.05  # cut while 8 A is still commanded


def test_normal_capacity_does_not_trip(make_bench: MakeBench) -> None:
    b = make_bench(**FREE_MID)
    b.run(1500, 8.0)
    assert all(s.error_code == 0 for s in b.statuses)
    assert b.plant.state.current_a == pytest.approx(8.0, abs=1e-3)
