"""The calibration fits take whatever a device may record and either fit it or say why
(CalibrationError): never another exception, never a non-finite result."""

from __future__ import annotations

import math
import warnings

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qdd_appliance.calibration.forceperamp import Step, fit_force_per_amp
from qdd_appliance.calibration.friction import Segment, SweepPlan, fit_friction
from qdd_appliance.errors import CalibrationError

PLAN = SweepPlan()
finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
# times from a few values too: repeated stamps must not break a fit
times = st.floats(min_value=0.0, max_value=1.0, allow_nan=False) | st.sampled_from(
    [0.3, 0.5, 0.7])
positions = st.floats(min_value=-0.1, max_value=0.1, allow_nan=False)


@st.composite
def segment(draw: st.DrawFn) -> Segment:
    amps = draw(st.sampled_from([0.5, -0.5, 1.1, -1.1]))
    if draw(st.booleans()):  # a plausible slide: a line with noise, at some speed
        v = draw(st.floats(min_value=-0.05, max_value=0.05))
        noise = draw(st.lists(st.floats(min_value=-1e-4, max_value=1e-4), min_size=60,
                              max_size=60))
        return Segment(amps, [(k / 75, v * k / 75 + e) for k, e in enumerate(noise)])
    return Segment(amps, draw(st.lists(st.tuples(times, positions), max_size=60)))


segments = st.lists(segment(), max_size=10)


@settings(max_examples=200, deadline=None)
@given(segments)
def test_fit_friction_fits_or_says_why(segs: list[Segment]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RankWarning from polyfit is a failure here
        try:
            fit = fit_friction(segs, PLAN, force_per_amp_n=9.7)
        except CalibrationError:
            return
    assert all(math.isfinite(v) for v in (fit.coulomb_n, fit.damping_n_s_per_m, fit.bias_n,
                                          fit.residual_rms_n))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.builds(Step, st.floats(min_value=0.1, max_value=2.0)
                          | st.sampled_from([0.6, 1.0]),
                          forces=st.lists(finite, max_size=30)), max_size=8))
def test_fit_force_per_amp_fits_or_says_why(steps: list[Step]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            fit = fit_force_per_amp(steps)
        except CalibrationError:
            return
    assert fit.force_per_amp_n_per_a > 0
    assert math.isfinite(fit.offset_n) and math.isfinite(fit.residual_rms_n)
    assert np.isfinite([f for _, f, _ in fit.steps]).all()
