"""Figures: every file is written, non-empty, of the expected size; circular intervals and muscle work."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from fixtures_results import study

from cyclecli.errors import UserInputError
from cyclecli.io.tables import read_table, write_table
from cyclecli.report import style
from cyclecli.report.build import build_report
from cyclecli.report.figures import circular_arcs, negative_work_J, positive_work_J


def png_size(path):
    data = path.read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_every_figure_written_non_empty_with_expected_size(tmp_path):
    targets, dirs = study(tmp_path)
    out = build_report(dirs, targets, tmp_path / "out")
    folder = tmp_path / "out"
    expected = ["figure3_tracking", "figure4_emg_timing", "figure5_excitation_magnitudes", "muscles_J7_forces",
                "muscles_J7_powers", "muscles_J7_work"]
    for stem in expected:
        png, pdf = folder / f"{stem}.png", folder / f"{stem}.pdf"
        assert png in out.paths and pdf in out.paths
        assert png.stat().st_size > 10_000 and pdf.stat().st_size > 5_000
        assert pdf.read_bytes()[:5] == b"%PDF-"
    # +-1 px: matplotlib < 3.10 truncates the figure's pixel size where later releases round it
    size = png_size(folder / "figure3_tracking.png")
    assert size == pytest.approx((round(style.DOUBLE_COLUMN_IN * style.DPI), round(8.2 * style.DPI)), abs=1)
    assert (folder / "report.md").read_text().count("![") == len(expected)
    assert out.muscle_criterion == "J7"
    assert not list(folder.glob(".*tmp"))
    # captions: conventions, the absent peak EMG and the estimated EMG timing are stated
    md = (folder / "report.md").read_text()
    assert "positive in extension" in md and "force of the foot on the pedal" in md
    assert "no normalised peak EMG" in md
    assert "ESTIMATE" in md
    # muscle work: the fixture's first muscle has a 20 W sinusoidal power at 90 rpm: W- = -A T / pi
    first = next(iter(out.muscle_work_J))
    assert out.muscle_work_J[first][1] == pytest.approx(-20.0 * (60 / 90) / np.pi, rel=5e-4)


def test_circular_intervals_split_at_zero():
    assert circular_arcs(20.0, 200.0) == [(20.0, 180.0)]
    pieces = circular_arcs(340.0, 130.0)
    assert pieces == [(340.0, 20.0), (0.0, 130.0)]
    assert sum(w for _, w in pieces) == pytest.approx(150.0)  # circular length offset - onset (mod 360)
    assert circular_arcs(-10.0, 370.0) == [(350.0, 10.0), (0.0, 10.0)]
    assert circular_arcs(0.0, 360.0) == [(0.0, 360.0)]      # whole revolution, as the model reads it
    assert circular_arcs(90.0, 90.0) == [(90.0, 0.0)]       # empty block


def test_negative_work_of_a_sinusoid_is_analytic():
    # P = A sin(2 pi t / T): negative work over a period is -A T / pi, positive work +A T / pi
    period, amp, n = 60.0 / 90.0, 50.0, 100
    t = np.arange(n) / n * period
    p = amp * np.sin(2 * np.pi * t / period + 0.7)
    assert negative_work_J(t, p) == pytest.approx(-amp * period / np.pi, rel=5e-4)
    assert positive_work_J(t, p) == pytest.approx(amp * period / np.pi, rel=5e-4)
    # net work of a pure sinusoid vanishes; of a constant power it is P T
    assert negative_work_J(t, p) + positive_work_J(t, p) == pytest.approx(0.0, abs=1e-9)
    assert positive_work_J(t, np.full(n, 3.0)) == pytest.approx(3.0 * period, rel=1e-12)


def test_work_agrees_with_the_model_integrator():
    # independent route: cyclecli.model.musculotendon.power.positive_negative_work_J on the explicitly closed cycle
    muscle = pytest.importorskip("cyclecli.model.musculotendon.power")
    rng = np.random.default_rng(3)
    n, period = 100, 0.65
    t = np.arange(n) / n * period + 12.0
    p = rng.normal(0.0, 40.0, n) + 15.0
    pos, neg = muscle.positive_negative_work_J(np.append(p, p[0]), np.append(t, t[0] + period))
    assert positive_work_J(t, p) == pytest.approx(float(pos), rel=1e-12)
    assert negative_work_J(t, p) == pytest.approx(float(neg), rel=1e-12)


def test_peak_emg_column_is_drawn_when_present(tmp_path):
    targets, dirs = study(tmp_path, criteria=("J7",))
    emg, meta = read_table(targets / "emg_targets.parquet")
    emg["peak_emg_norm"] = np.linspace(0.2, 0.8, len(emg))
    write_table(emg, targets / "emg_targets.parquet", kind="emg_targets", schema_version=1)
    build_report(dirs, targets, tmp_path / "out", formats=("png",))
    md = (tmp_path / "out" / "report.md").read_text()
    assert "normalised peak EMG (± 1 SD" in md
    assert not list((tmp_path / "out").glob("*.pdf"))


def test_bad_inputs_write_nothing(tmp_path):
    targets, dirs = study(tmp_path, criteria=("J6",), with_simulation=False)
    out = tmp_path / "out"
    with pytest.raises(UserInputError, match="simulation.parquet"):
        build_report(dirs, targets, out, muscle_criterion="J6")
    with pytest.raises(UserInputError, match="muscle_criterion"):
        build_report(dirs, targets, out, muscle_criterion="J9")
    assert not out.exists() or not any(out.iterdir())
    # default criterion without simulation: report without muscle figures
    rep = build_report(dirs, targets, out, formats=("png",))
    assert rep.muscle_criterion is None and not list(out.glob("muscles_*"))


def test_simulation_missing_column_named(tmp_path, caplog):
    targets, dirs = study(tmp_path, criteria=("J7",))
    sim, _ = read_table(dirs[0] / "simulation.parquet")
    write_table(sim.drop(columns=["power_W"]), dirs[0] / "simulation.parquet", kind="simulation_result",
                schema_version=1)
    with pytest.raises(UserInputError, match=r"\[power_W\]"):
        build_report(dirs, targets, tmp_path / "out", muscle_criterion="J7")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
    # by default the report is still written, without the muscle figures, and says why
    rep = build_report(dirs, targets, tmp_path / "out", formats=("png",))
    assert rep.muscle_criterion is None and "power_W" in caplog.text
    assert (tmp_path / "out" / "figure3_tracking.png").exists()
