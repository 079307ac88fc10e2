"""The virtual plant's disturbances: breathing, a sudden movement, CSV motion, the surface
they move in the physics, make_disturbance.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from qdd_appliance.errors import ConfigError
from qdd_appliance.plant.disturbance import Breathing, CsvMotion, NoMotion, Sudden, make_disturbance

from .physicshelp import BARE_TISSUE, Recorder, _physics

# --- disturbances --------------------------------------------------------------------------


def test_breathing_amplitude_and_period() -> None:
    b = Breathing()
    period = 60.0 / 14.6
    assert b.amplitude_m == pytest.approx(0.0099)
    samples = [b(i * period / 1000) for i in range(1001)]
    assert max(samples) == pytest.approx(0.0099, rel=1e-4)
    assert min(samples) == pytest.approx(-0.0099, rel=1e-4)
    assert b(period / 4) == pytest.approx(0.0099, rel=1e-9)
    assert b(period / 2) == pytest.approx(0.0, abs=1e-12)
    for t in (0.3, 1.1, 2.7):
        assert b(t + period) == pytest.approx(b(t), abs=1e-12)
        assert b(t + period / 2) == pytest.approx(-b(t), abs=1e-12)
    late = Breathing(start_s=3.0)
    assert late(2.99) == 0.0
    assert late(3.0 + period / 4) == pytest.approx(0.0099)


def test_sudden_movement_shape() -> None:
    start = 1.0
    s = Sudden(start_s=start)
    assert s(start) == 0.0
    assert s(start - 0.5) == 0.0
    assert s(start + 0.125) == pytest.approx(0.010)  # half way up at half the rise
    assert s(start + 0.25) == pytest.approx(0.020)  # peak at start + 0.25 s
    assert s(start + 0.375) == pytest.approx(0.010)
    assert s(start + 0.5) == pytest.approx(0.0, abs=1e-12)  # back at start + 0.5 s
    assert s(start + 0.7) == 0.0
    rise = [s(start + i * 0.25 / 100) for i in range(101)]
    assert all(b >= a for a, b in itertools.pairwise(rise))
    curve = [s(start + i * 0.5 / 1000) for i in range(1001)]
    assert max(curve) == pytest.approx(0.020, abs=1e-9)
    assert min(curve) >= 0.0


def test_disturbance_moves_the_surface_in_the_physics() -> None:
    dist = Sudden(start_s=0.1)
    ph = _physics(dist, surface_m=0.03, platform_lead_m=0.0)  # ideal source: exact surface
    ph.advance(0.35, lambda s: 0.0)  # t = 0.35 = peak
    assert ph.state.surface_m == pytest.approx(0.03 - 0.02, abs=1e-4)
    ph.advance(0.3, lambda s: 0.0)
    assert ph.state.surface_m == pytest.approx(0.03, abs=1e-9)


def test_moving_tissue_pushes_a_resting_probe() -> None:
    # the probe rests against the tissue; the surface then rises toward it by 20 mm
    ph = _physics(Sudden(start_s=0.2), surface_m=0.032, start_position_m=0.030,
                  tissue_stiffness=1e6, **BARE_TISSUE)
    ph.advance(0.2, lambda s: 0.3)
    x0 = ph.state.x
    rec = Recorder(0.3)
    ph.advance(0.25, rec)
    assert ph.state.x < x0 - 0.01  # pushed back by more than 10 mm
    assert rec.contact_max > 1.0


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "motion.csv"
    path.write_text(text)
    return path


def test_csv_motion_interpolates(tmp_path: Path) -> None:
    path = _write(tmp_path, "t_s,displacement_mm\n# a comment\n0,0\n\n1,10\n2,-4\n")
    m = CsvMotion(path)
    assert m(-1.0) == 0.0
    assert m(0.0) == 0.0
    assert m(0.5) == pytest.approx(0.005)
    assert m(1.0) == pytest.approx(0.010)
    assert m(1.25) == pytest.approx(0.0065)
    assert m(2.0) == pytest.approx(-0.004)
    assert m(99.0) == pytest.approx(-0.004)
    made = make_disturbance("csv", csv_path=str(path))
    assert made(0.5) == pytest.approx(0.005)


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("t_s,displacement_mm\n0,0\nabc,1\n", 3, "expected"),
        ("0,0\n1,1\n2\n", 3, "expected"),
        ("0,0\n1,1\n1,2\n", 3, "increase"),
        ("0,0\n2,1\n1,2\n", 3, "increase"),
        ("0,0\n1,nan\n", 2, "finite"),
        ("0,0\n1,1\n2,1\ninf,3\n", 4, "finite"),
    ],
)
def test_csv_motion_bad_lines_name_the_line(tmp_path: Path, text: str, line: int,
                                            words: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        CsvMotion(path)
    assert f"line {line}:" in str(err.value)
    assert words in str(err.value)
    assert err.value.source == str(path)


def test_csv_motion_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="at least two rows"):
        CsvMotion(_write(tmp_path, "t_s,displacement_mm\n0,1\n"))
    with pytest.raises(ConfigError, match="cannot read"):
        CsvMotion(tmp_path / "missing.csv")
    with pytest.raises(ConfigError, match="csv path"):
        make_disturbance("csv")
    with pytest.raises(ConfigError, match="unknown motion"):
        make_disturbance("earthquake")


def test_make_disturbance_kinds() -> None:
    assert isinstance(make_disturbance("none"), NoMotion)
    assert make_disturbance("breathing") == Breathing()
    assert make_disturbance("sudden", start_s=1.5, amplitude_m=0.01) == Sudden(
        height_m=0.01, start_s=1.5)
