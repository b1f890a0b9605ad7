"""C3D trial files: the structural pre-check and the reader behind :func:`cyclecli.io.trial.read_trial`.

A C3D file holds the markers (POINT) and the analog channels named by the trial's metadata; the pre-check reads
the header and the parameter section itself, so that a damaged file is a :class:`~cyclecli.errors.UserInputError`
naming it instead of a crash inside ezc3d.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cyclecli.conventions import MARKERS
from cyclecli.errors import UserInputError
from cyclecli.processing.trial import ANALOG_CHANNELS


def read_c3d(path: Path, meta, toml: Path):
    """Markers, analog channels, their time stamps and rates and the events of a C3D trial file.

    ``meta`` is the trial's :class:`~cyclecli.io.trial.TrialMetadata` (labels, units, axes); ``toml`` the metadata
    file named in error messages. Returns ``(video_time, points, analog_time, channels, rates, events)``.
    """
    import ezc3d

    _precheck_c3d(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as exc:  # ezc3d raises plain RuntimeError/IOError for unreadable files
        raise UserInputError(f"cannot read the C3D file ({exc})", path=path) from None
    params = c["parameters"]
    try:
        point_rate = float(np.ravel(params["POINT"]["RATE"]["value"])[0])
        analog_rate = float(np.ravel(params["ANALOG"]["RATE"]["value"])[0])
    except (KeyError, IndexError):
        raise UserInputError("missing POINT:RATE or ANALOG:RATE", path=path, key="RATE") from None
    for name, rate, key in (("POINT:RATE", point_rate, "trial.video_rate_hz"),
                            ("ANALOG:RATE", analog_rate, "trial.analog_rate_hz")):
        if not rate > 0:
            raise UserInputError(f"{name} is {rate}; expected a positive rate", path=path, key=name)
        stated = getattr(meta.trial, key.split(".")[1])
        if stated is not None and abs(stated / rate - 1.0) > 1e-6:
            raise UserInputError(f"{stated} Hz disagrees with {name} = {rate} Hz in {path.name}", path=toml,
                                 key=key)
    units = [str(u).strip() for u in np.ravel(params["POINT"].get("UNITS", {}).get("value", []))]
    if units and units[0] and units[0] != meta.units.markers:
        raise UserInputError(f"'{meta.units.markers}' disagrees with POINT:UNITS = '{units[0]}' in {path.name}",
                             path=toml, key="units.markers")
    point_labels = [str(s).strip() for s in params["POINT"]["LABELS"]["value"]]
    analog_labels = [str(s).strip() for s in params["ANALOG"]["LABELS"]["value"]]
    pts = np.asarray(c["data"]["points"], dtype=float)
    ana = np.asarray(c["data"]["analogs"], dtype=float)
    points = {}
    (i_fwd, s_fwd), (i_up, s_up) = meta.c3d.index_and_sign()
    for role in MARKERS:
        label = getattr(meta.markers, role)
        if label not in point_labels:
            raise UserInputError(f"no point labelled '{label}' (markers.{role}); found {', '.join(point_labels)}",
                                 path=path, key=label)
        i = point_labels.index(label)
        # C3D points are 3-D; the [c3d] table says which lab axes are the sagittal x (forward) and y (up) of
        # docs/design.md (default X, Y): the only place the lab frame is turned into ours. ezc3d returns NaN
        # for samples whose residual is negative (invalid in the C3D standard): they become gaps
        points[role] = np.column_stack([s_fwd * pts[i_fwd, i, :], s_up * pts[i_up, i, :]])
    channels = {}
    for role in ANALOG_CHANNELS:
        label = getattr(meta.analog, role)
        if label not in analog_labels:
            raise UserInputError(f"no analog channel labelled '{label}' (analog.{role}); found "
                                 f"{', '.join(analog_labels)}", path=path, key=label)
        channels[role] = ana[0, analog_labels.index(label), :].copy()
    n_frames, n_analog = pts.shape[2], ana.shape[2]
    _check_c3d_complete(path, c, n_frames, n_analog, point_rate, analog_rate)
    video_time = np.arange(n_frames) / point_rate
    analog_time = np.arange(n_analog) / analog_rate
    for role, v in list(points.items()) + list(channels.items()):
        if np.isinf(v).any():
            raise UserInputError("infinite values", path=path, key=role)
    first_frame = int(c["header"]["points"].get("first_frame", 0))
    events = _c3d_events(params, path, offset_s=first_frame / point_rate)
    return video_time, points, analog_time, channels, (point_rate, analog_rate), events


def _c3d_events(params: dict, path: Path, *, offset_s: float) -> tuple:
    """``(context, label, time_s)`` of every event of the C3D ``EVENT`` group (empty when it has none).

    ``EVENT:TIMES`` holds (minutes, seconds) from the start of the capture; ``time_s`` is on the trial's time
    axis, which starts at the first stored frame (``offset_s`` = first frame / point rate). Events are passed
    through to the processed files' metadata; cyclecli itself cuts cycles from the crank angle, not from events.
    """
    group = params.get("EVENT")
    if not group or "TIMES" not in group:
        return ()
    times = np.asarray(group["TIMES"]["value"], dtype=float)
    if times.size == 0:
        return ()
    if times.ndim != 2 or times.shape[0] != 2:
        raise UserInputError(f"EVENT:TIMES has shape {times.shape}; expected (2, n) minutes and seconds", path=path,
                             key="EVENT:TIMES")
    n = times.shape[1]
    labels = [str(v).strip() for v in np.ravel(group.get("LABELS", {}).get("value", []))]
    contexts = [str(v).strip() for v in np.ravel(group.get("CONTEXTS", {}).get("value", []))]
    used = group.get("USED", {}).get("value", [n])
    n = min(n, int(np.ravel(used)[0]) if np.size(used) else n)
    out = []
    for k in range(n):
        t = 60.0 * times[0, k] + times[1, k] - offset_s
        if not np.isfinite(t):
            raise UserInputError(f"event {k + 1} has a non-finite time", path=path, key="EVENT:TIMES")
        out.append((contexts[k] if k < len(contexts) else "", labels[k] if k < len(labels) else "", float(t)))
    return tuple(sorted(out, key=lambda e: e[2]))


C3D_BLOCK_BYTES = 512
"""C3D files are made of 512-byte blocks (C3D.org, "The C3D File Format User Guide", 2008, ch. 2)."""

_C3D_PROCESSOR_ENDIAN = {84: "<", 85: "<", 86: ">"}
"""Processor type (byte 4 of the parameter section header) -> byte order of integers: Intel, DEC, MIPS."""


def _precheck_c3d(path: Path) -> None:
    """Check the structure of a C3D file before ezc3d reads it (a damaged parameter section can make ezc3d
    allocate and loop for minutes, and a truncated data section is read without complaint).

    Checks, after the C3D User Guide (C3D.org 2008, ch. 2-4): the header key (byte 2 = 0x50), a parameter
    section of whole blocks inside the file with a known processor type, every parameter record inside the
    section, POINT:USED and ANALOG:USED agreeing with the header, and a data section that fits the file.
    """
    import struct

    data = path.read_bytes()
    bad = "a truncated or damaged C3D file"
    if len(data) < C3D_BLOCK_BYTES or data[1] != 0x50 or data[0] < 2:
        raise UserInputError(f"no C3D header (first block): {bad}", path=path)
    pstart = (data[0] - 1) * C3D_BLOCK_BYTES
    if pstart + 4 > len(data):
        raise UserInputError(f"the parameter section starts beyond the end of the file: {bad}", path=path)
    n_blocks, proc = data[pstart + 2], data[pstart + 3]
    endian = _C3D_PROCESSOR_ENDIAN.get(proc)
    pend = pstart + n_blocks * C3D_BLOCK_BYTES
    if endian is None or n_blocks == 0 or pend > len(data):
        raise UserInputError(f"parameter section header (processor type {proc}, {n_blocks} blocks): {bad}",
                             path=path)
    groups, ints = {}, {}
    i = pstart + 4
    while i + 2 <= pend:
        n_chars, gid = struct.unpack("bb", data[i:i + 2])
        if n_chars == 0:
            break
        name_end = i + 2 + abs(n_chars)
        if name_end + 2 > pend:
            raise UserInputError(f"parameter record at byte {i} runs past the parameter section: {bad}", path=path)
        name = data[i + 2:name_end].decode("ascii", "replace").strip().upper()
        offset = struct.unpack(endian + "h", data[name_end:name_end + 2])[0]
        body = name_end + 2
        if gid < 0:
            groups[-gid] = name
        else:
            if body + 2 > pend:
                raise UserInputError(f"parameter {name!r} runs past the parameter section: {bad}", path=path)
            dtype, n_dims = struct.unpack("bb", data[body:body + 2])
            if dtype not in (-1, 1, 2, 4) or n_dims < 0 or body + 2 + n_dims > pend:
                raise UserInputError(f"parameter {name!r}: data type {dtype}, {n_dims} dimensions: {bad}", path=path)
            dims = data[body + 2:body + 2 + n_dims]
            size = abs(dtype) * int(np.prod(list(dims), dtype=np.int64)) if n_dims else abs(dtype)
            value = body + 2 + n_dims
            if value + size > pend:
                raise UserInputError(f"parameter {name!r} ({size} bytes) runs past the parameter section: {bad}",
                                     path=path)
            if dtype == 2 and size == 2:
                ints[(gid, name)] = struct.unpack(endian + "h", data[value:value + 2])[0]
        if offset == 0:
            break
        nxt = name_end + offset
        if offset < 0 or nxt <= i or nxt > pend:
            raise UserInputError(f"parameter record at byte {i} points outside the parameter section: {bad}",
                                 path=path)
        i = nxt
    ids = {v: k for k, v in groups.items()}
    n_points, analog_per_frame, first, last = struct.unpack(endian + "HHHH", data[2:10])
    used = {g: ints.get((ids.get(g), "USED")) for g in ("POINT", "ANALOG")}
    if used["POINT"] is not None and used["POINT"] != n_points:
        raise UserInputError(f"POINT:USED = {used['POINT']} but the header has {n_points} points: {bad}", path=path)
    ratio = struct.unpack(endian + "H", data[18:20])[0]
    if used["ANALOG"] is not None and ratio and used["ANALOG"] * ratio != analog_per_frame:
        raise UserInputError(f"ANALOG:USED = {used['ANALOG']} x {ratio} samples per frame, but the header has "
                             f"{analog_per_frame} analog samples per frame: {bad}", path=path)
    data_block = struct.unpack(endian + "H", data[16:18])[0]
    if data_block < 2 or (data_block - 1) * C3D_BLOCK_BYTES < pend:
        raise UserInputError(f"the data section (block {data_block}) overlaps the header or parameters: {bad}",
                             path=path)
    if last != 0xFFFF:
        if last < first:
            raise UserInputError(f"frames {first}-{last} in the header: {bad}", path=path)
        # 4-byte floats when the scale factor (header words 7-8) is negative; its sign bit is the top bit of
        # byte 10 + 3 (Intel, IEEE little-endian), of byte 10 + 1 (DEC: VAX F-float) or of byte 10 (MIPS)
        sign_byte = {84: 13, 85: 11, 86: 10}[proc]
        value_bytes = 4 if data[sign_byte] & 0x80 else 2
        end = (data_block - 1) * C3D_BLOCK_BYTES + (last - first + 1) * (4 * n_points + analog_per_frame) * \
            value_bytes
        if end > len(data):
            raise UserInputError(f"{len(data)} bytes, but the header's {last - first + 1} frames need {end}: "
                                 f"{bad}", path=path)


def _check_c3d_complete(path: Path, c, n_frames: int, n_analog: int, point_rate: float,
                        analog_rate: float) -> None:
    """The C3D holds exactly the frames its header announces (ezc3d reads a truncated file without complaint,
    shrinking the frame range it reports).

    The data section starts at block ``header word 9`` and holds, per frame, 4 values per point and the analog
    samples of the frame, as 4-byte floats when POINT:SCALE < 0 and 2-byte integers otherwise (C3D User Guide,
    ch. 3-4). Missing bytes mean a truncated file; more than a block of padding beyond the end means a header
    that announces fewer frames than the file holds.
    """
    import struct

    h = c["header"]
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(C3D_BLOCK_BYTES)
        param_block = head[0] if head else 0
        fh.seek(max(param_block - 1, 0) * C3D_BLOCK_BYTES + 3)
        proc = fh.read(1)
    endian = _C3D_PROCESSOR_ENDIAN.get(proc[0] if proc else -1)
    if endian is None or len(head) < 20:
        raise UserInputError("not a C3D file: no processor type in the parameter section", path=path)
    # the header as written: ezc3d shrinks its own copy of the frame range to what it could read
    first, last = struct.unpack(endian + "HH", head[6:10])
    data_start_block = struct.unpack(endian + "h", head[16:18])[0]
    expect_frames = last - first + 1
    # more than 65535 frames do not fit the header word (POINT:FRAMES holds them): only the size check below
    if last != 0xFFFF and n_frames != expect_frames:
        raise UserInputError(f"the header announces frames {first}-{last} ({expect_frames}), the file holds "
                             f"{n_frames}: a truncated or damaged file", path=path)
    ratio = analog_rate / point_rate
    if n_analog != round(n_frames * ratio):
        raise UserInputError(f"{n_analog} analog samples for {n_frames} frames at {ratio:g} samples per frame: a "
                             "truncated or damaged file", path=path)
    try:
        scale = float(np.ravel(c["parameters"]["POINT"]["SCALE"]["value"])[0])
    except (KeyError, IndexError):
        raise UserInputError("missing POINT:SCALE", path=path, key="POINT:SCALE") from None
    value_bytes = 4 if scale < 0 else 2
    n_points = int(h["points"]["size"])
    n_channels = int(h["analogs"]["size"])
    per_frame = 4 * n_points + (n_channels * int(round(ratio)) if n_channels else 0)
    end = (data_start_block - 1) * C3D_BLOCK_BYTES + n_frames * per_frame * value_bytes
    if data_start_block < 2 or size < end:
        raise UserInputError(f"{size} bytes, but the header's {n_frames} frames of {n_points} points and "
                             f"{n_channels} analog channels need {end}: a truncated or damaged file", path=path)
    padded = -(-end // C3D_BLOCK_BYTES) * C3D_BLOCK_BYTES + C3D_BLOCK_BYTES
    if size > padded:
        raise UserInputError(f"{size - end} bytes after the {n_frames} frames the header announces: a damaged "
                             "header (frame count) or a damaged file", path=path)
