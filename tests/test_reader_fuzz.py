"""Property-based tests of every reader (issue 16): random corruptions of valid files never give a traceback,
only a :class:`UserInputError` naming the corrupted file, and never a result computed from partially read data.

Each reader starts from a small valid file set, applies 1-3 random corruptions (truncation, deleted, inserted,
replaced or flipped bytes, deleted or duplicated lines) to one file and reads. Success is allowed (a corruption
can be a valid file: a digit changed), but then the result must be whole: as many samples as the corrupted
file holds rows or frames, and a TOML that :mod:`tomllib` parses in full. Bounded for CI: 200 examples per
reader (``CYCLECLI_FUZZ_EXAMPLES`` to change), derandomised so every run tries the same files.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from cyclecli.errors import UserInputError  # noqa: E402

N_EXAMPLES = int(os.environ.get("CYCLECLI_FUZZ_EXAMPLES", "200"))
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None, derandomize=True, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large])

NOISE = st.one_of(
    st.sampled_from([b"", b"]", b"[", b"=", b'"', b"'", b"\n", b",", b"#", b"nan", b"inf", b"-", b"1e400",
                     b"\x00", b"\xff\xfe", b"[trial]", b"x", b"0", b"  ", b"\r\n", b";", b"\t", b"[[a]]",
                     b"9999999999", b"-0.0", b"\xc3"]),
    st.binary(min_size=1, max_size=8))


@st.composite
def corruptions(draw):
    """A list of (kind, position, length, payload) edits, positions as fractions of the current size."""
    ops = st.tuples(st.sampled_from(["truncate", "delete", "insert", "replace", "flip", "del_line", "dup_line"]),
                    st.floats(0.0, 1.0, allow_nan=False), st.integers(1, 64), NOISE)
    return draw(st.lists(ops, min_size=1, max_size=3))


def corrupt(data: bytes, ops) -> bytes:
    """Apply the edits of :func:`corruptions` to ``data``."""
    b = bytearray(data)
    for kind, frac, length, payload in ops:
        n = len(b)
        i = min(int(frac * n), max(n - 1, 0))
        if kind == "truncate":
            del b[i:]
        elif kind == "delete":
            del b[i:i + length]
        elif kind == "insert":
            b[i:i] = payload
        elif kind == "replace":
            b[i:i + len(payload)] = payload
        elif kind == "flip" and n:
            b[i] ^= 1 << (length % 8)
        elif kind in ("del_line", "dup_line"):
            lines = bytes(b).split(b"\n")
            k = min(int(frac * len(lines)), len(lines) - 1)
            if kind == "del_line":
                del lines[k]
            else:
                lines.insert(k, lines[k])
            b = bytearray(b"\n".join(lines))
    return bytes(b)


@contextlib.contextmanager
def corrupted_copy(src_dir: Path, name: str, ops):
    """A temporary copy of ``src_dir`` with file ``name`` corrupted by ``ops``; yields (folder, corrupted path)."""
    with tempfile.TemporaryDirectory(prefix="cyclecli-fuzz-") as d:
        dst = Path(d) / "in"
        shutil.copytree(src_dir, dst)
        target = dst / name
        target.write_bytes(corrupt(target.read_bytes(), ops))
        yield dst, target


def expect_clean(call, corrupted: Path):
    """Run ``call``; a UserInputError must name ``corrupted``; any other exception fails the test. Returns the
    result, or None after a UserInputError."""
    try:
        return call()
    except UserInputError as exc:
        assert corrupted.name in str(exc), f"error does not name {corrupted.name}: {exc}"
        assert "\n" not in str(exc), f"not one line: {exc!r}"
        return None


def data_rows(path: Path) -> int:
    """Data records of a CSV counted independently of pandas (the csv module): non-blank rows after the header."""
    import csv
    import io

    rows = [r for r in csv.reader(io.StringIO(path.read_bytes().decode("utf-8"), newline=""))
            if any(f.strip() for f in r)]
    return len(rows) - 1


def assert_whole_toml(path: Path):
    """A reader succeeded: the corrupted file must still be a complete TOML document."""
    tomllib.loads(path.read_bytes().decode("utf-8"))


# --- valid file sets, written once ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    from fixtures_trial import SyntheticTrial, write_trial

    base = tmp_path_factory.mktemp("fuzz-trials")
    short = SyntheticTrial(duration_s=1.0)
    out = {}
    for fmt in ("csv", "parquet", "c3d"):
        folder = base / fmt
        toml = write_trial(folder, fmt=fmt, trial=short)
        out[fmt] = (folder, toml.name)
    return out


@pytest.fixture(scope="module")
def targets_dir(tmp_path_factory):
    from test_cli_optimize import write_twin_targets

    folder = tmp_path_factory.mktemp("fuzz-targets")
    write_twin_targets(folder)
    shutil.copy(Path(__file__).resolve().parents[1] / "cyclecli" / "data" / "emg_timing_neptune1997.csv",
                folder / "emg_timing.csv")
    return folder


# --- raw trials -------------------------------------------------------------------------------------------

@FUZZ
@given(ops=corruptions())
def test_trial_toml(trials, ops):
    from cyclecli.io.trial import read_trial, scan_trials

    folder, name = trials["csv"]
    with corrupted_copy(folder, name, ops) as (d, target):
        raw = expect_clean(lambda: read_trial(target), target)
        if raw is not None:
            assert_whole_toml(target)
        # a folder with this file: found, or an error naming it (never skipped silently)
        found = expect_clean(lambda: scan_trials([d]), target)
        if found is not None:
            assert target in found.trials or any(f.path == str(target) for f in found.ignored)
            if target not in found.trials:
                assert "trial" not in tomllib.loads(target.read_text(encoding="utf-8"))


@FUZZ
@given(ops=corruptions(), which=st.sampled_from(["video", "analog"]))
def test_trial_csv(trials, ops, which):
    from cyclecli.io.trial import read_trial

    folder, name = trials["csv"]
    data_name = name.replace(".toml", f".{which}.csv")
    with corrupted_copy(folder, data_name, ops) as (d, target):
        raw = expect_clean(lambda: read_trial(d / name), target)
        if raw is not None:
            n = raw.video_time_s.size if which == "video" else raw.analog_time_s.size
            assert n == data_rows(target), "rows lost or invented"


@FUZZ
@given(ops=corruptions(), which=st.sampled_from(["video", "analog"]))
def test_trial_parquet(trials, ops, which):
    import pyarrow.parquet as pq

    from cyclecli.io.trial import read_trial

    folder, name = trials["parquet"]
    data_name = name.replace(".toml", f".{which}.parquet")
    n0 = pq.read_metadata(folder / data_name).num_rows
    with corrupted_copy(folder, data_name, ops) as (d, target):
        raw = expect_clean(lambda: read_trial(d / name), target)
        if raw is not None:
            n = raw.video_time_s.size if which == "video" else raw.analog_time_s.size
            assert n == n0 == pq.read_metadata(target).num_rows


@FUZZ
@given(ops=corruptions())
def test_trial_c3d(trials, ops):
    from cyclecli.io.trial import read_trial

    folder, name = trials["c3d"]
    c3d_name = next(p.name for p in folder.iterdir() if p.suffix == ".c3d")
    ref = read_trial(folder / name)
    with corrupted_copy(folder, c3d_name, ops) as (d, target):
        raw = expect_clean(lambda: read_trial(d / name), target)
        if raw is not None:
            # a whole read: every frame and analog sample of the original (corruptions change values, never
            # silently the amount of data)
            assert raw.video_time_s.size == ref.video_time_s.size
            assert raw.analog_time_s.size == ref.analog_time_s.size


# --- optimisation inputs ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def toml_inputs(tmp_path_factory):
    """Valid excitation, criterion, optimize-config, process-config and pipeline TOML files."""
    root = Path(__file__).resolve().parents[1]
    d = tmp_path_factory.mktemp("fuzz-toml")
    shutil.copy(root / "cyclecli" / "model" / "data" / "example_excitations.toml", d / "excitations.toml")
    (d / "criterion.toml").write_text('[criterion]\nname = "forces"\n'
                                      'terms = [["pedal_force_x", 1.0], ["pedal_force_y", 2.0], '
                                      '["emg_timing", 0.5]]\n')
    (d / "optimize.toml").write_text('revolutions = 4\nbatch_size = 0\nbackend = "threads"\n'
                                     '[anneal]\nt0 = 50.0\nrt = 0.5\nns = 2\nnt = 1\nmaxevl = 100\n'
                                     '[problem]\nonset_bounds_deg = [-60.0, 300.0]\ncadence_band_rpm = 2.0\n')
    (d / "process.toml").write_text('[process]\nmarker_cutoff_hz = 8.0\nn_points = 50\n'
                                    'filter_convention = "winter"\n')
    shutil.copy(root / "pipelines" / "quickstart.toml", d / "pipeline.toml")
    return d


def _read_toml_input(kind: str, path: Path):
    if kind == "excitations":
        from cyclecli.io.excitations import read_excitations

        return read_excitations(path)
    if kind == "criterion":
        from cyclecli.io.optimize_results import load_criterion

        return load_criterion(str(path))
    if kind == "optimize":
        from cyclecli.stages.optimize import load_optimize_config

        return load_optimize_config(path)
    if kind == "process":
        from cyclecli.stages.process import build_config

        return build_config(path)
    from cyclecli.pipeline.schema import load_pipeline

    return load_pipeline(path)


@pytest.mark.parametrize("kind", ["excitations", "criterion", "optimize", "process", "pipeline"])
def test_toml_inputs(toml_inputs, kind):
    @FUZZ
    @given(ops=corruptions())
    def run(ops):
        with corrupted_copy(toml_inputs, f"{kind}.toml", ops) as (_, target):
            if expect_clean(lambda: _read_toml_input(kind, target), target) is not None:
                assert_whole_toml(target)

    assert _read_toml_input(kind, toml_inputs / f"{kind}.toml") is not None  # the valid file reads
    run()


@FUZZ
@given(ops=corruptions(), which=st.sampled_from(["targets.parquet", "emg_targets.parquet"]))
def test_targets(targets_dir, ops, which):
    from cyclecli.io.targets import read_targets

    ref = read_targets(targets_dir)
    with corrupted_copy(targets_dir, which, ops) as (d, target):
        t = expect_clean(lambda: read_targets(d), target)
        if t is not None:
            assert t.mean.shape == ref.mean.shape and t.sd.shape == ref.sd.shape
            assert (t.emg is None) == (ref.emg is None)
            if t.emg is not None:
                assert len(t.emg.groups) == len(ref.emg.groups)


@FUZZ
@given(ops=corruptions())
def test_emg_timing_csv(targets_dir, ops):
    from cyclecli.io.targets import read_emg_timing

    n0 = len(read_emg_timing(targets_dir / "emg_timing.csv").groups)
    with corrupted_copy(targets_dir, "emg_timing.csv", ops) as (_, target):
        emg = expect_clean(lambda: read_emg_timing(target), target)
        if emg is not None:
            assert len(emg.groups) == data_rows(target) <= n0 + 1


def test_corruptions_are_applied():
    """The harness itself: each edit changes the bytes as described."""
    data = b"ab\ncd\nef"
    assert corrupt(data, [("truncate", 0.5, 1, b"")]) == b"ab\nc"
    assert corrupt(data, [("delete", 0.0, 3, b"")]) == b"cd\nef"
    assert corrupt(data, [("insert", 0.0, 1, b"X")]) == b"Xab\ncd\nef"
    assert corrupt(data, [("del_line", 0.5, 1, b"")]) == b"ab\nef"
    assert corrupt(data, [("dup_line", 0.0, 1, b"")]) == b"ab\nab\ncd\nef"
    assert corrupt(data, [("flip", 0.0, 1, b"")]) == bytes([ord("a") ^ 2]) + data[1:]
    assert np.all([corrupt(data, [("replace", 0.0, 1, b"ZZ")]) == b"ZZ\ncd\nef"])
