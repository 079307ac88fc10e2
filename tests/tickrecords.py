"""A tick's record for the interlocks' tests: a quiet tick in contact (5 N held at 20 mm,
the probe still, the FT300 agreeing), any field changed by keyword. The estimate's fields
(``force_n``, ``position_m``, ``velocity_m_s``, ``residual_n``) go into its Estimate."""

from __future__ import annotations

import math
from typing import Any

from qdd_appliance.estimation.kalman import Estimate
from qdd_appliance.protocol import MotorStatus
from qdd_appliance.safety.record import TickRecord
from qdd_appliance.safety.states import State

_ESTIMATE = {"force_n": 5.0, "position_m": 0.02, "velocity_m_s": 0.0, "residual_n": 0.0}


def tick_record(t: float, state: State = State.IN_CONTACT, **kw: Any) -> TickRecord:
    est = {k: kw.pop(k, v) for k, v in _ESTIMATE.items()}
    estimate = Estimate(t, est["force_n"], 0.01, est["position_m"], 1e-8,
                        est["velocity_m_s"], est["force_n"], math.nan, -math.inf, 0,
                        est["residual_n"], 0.0)
    fields: dict[str, Any] = {
        "t": t, "state": state, "status": MotorStatus(104, 0.0, 0.0, 0.5, 30.0, 0),
        "status_age_s": 0.0, "new_status": True, "status_surplus": 0,
        "estimate": estimate, "estimator_ok": True, "force_rate_n_s": 0.0,
        "ft_pair_min_n": 5.0, "ft_latest_n": math.nan, "ft_age_s": 0.0, "ft_ref_n": 5.0,
        "ft_ref_x_m": 0.02, "model_force_n": math.nan, "commanded_a": math.nan,
        "motor_velocity_m_s": est["velocity_m_s"], "encoder_speed_m_s": est["velocity_m_s"],
        "setpoint_n": math.nan, "missed": 0}
    unknown = set(kw) - set(fields)
    if unknown:
        raise TypeError(f"no such field: {sorted(unknown)}")
    fields.update(kw)
    return TickRecord(**fields)
