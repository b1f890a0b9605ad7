"""Bit-identity gate (issue 15): run the same work with two trees of cyclecli and compare every output file.

Usage::

    python3 bench/identical_outputs.py --a COMMIT [--b DIR_OR_COMMIT] [--keep DIR] [--skip-pipeline]

``--a`` / ``--b``: a commit (checked out into a temporary detached worktree of this repository) or a directory
(a checkout; default ``.``). For each side, in a fresh temporary run folder with its own copy of the tree's
``pipelines/`` and ``sample_data/`` and its own numba cache (persistent per side under
/tmp/identical_cache/<key>; a commit's outputs are stored there and reused):

1. ``python3 -m cyclecli run pipelines/neptune_hull_1998_ci.toml`` (process, inverse dynamics, J4/J6/J7/JNEG/J4EMG x
   2 seeds at 20 evaluations, study analyses, report, figures);
2. ``python3 -m cyclecli simulate`` of the shipped example with rk4, etdrk4, ros2 and radau.

Then every output file is compared: Parquet column by column, bitwise (NaN == NaN), names, dtypes and metadata
(provenance keys ignored); JSON recursively (timing / provenance keys ignored); PNG byte for byte; PDF with its
dates removed; other text line by line. Prints each difference; exit 0 only when nothing differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

MAIN = Path(__file__).resolve().parents[1]  # the repository this script belongs to
IGNORED_KEY = re.compile(r"(time|elapsed|duration|seconds|created|started|finished|version|git|host|commit|"
                         r"python|numba|platform|pid|wall|cpu|date|path|dir|file|command|argv|log|machine|user|"
                         r"when|stamp|mtime|cache|sha|hash|source)", re.I)
DATA_KEY_OK = re.compile(r"^(time_s|(?!wall_time_s$|elapsed_s$|cpu_time_s$).*_s)$")
PATHLIKE = re.compile(r"(/tmp/\S*|/work/\S*)")


def _tree(spec, tmp):
    p = Path(spec)
    if p.is_dir():
        return p.resolve(), None
    wt = Path(tmp) / f"wt_{spec}"
    subprocess.run(["git", "-C", str(MAIN), "worktree", "add", "--detach", "-f", str(wt), spec], check=True,
                   capture_output=True)
    return wt, wt


def _run_side(tree, run_dir, cache, skip_pipeline):
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache), CI="true")
    shutil.copytree(tree / "pipelines", run_dir / "pipelines")
    shutil.copytree(tree / "sample_data", run_dir / "sample_data")
    cmds = []
    if not skip_pipeline:
        cmds.append([sys.executable, "-m", "cyclecli", "run", "pipelines/neptune_hull_1998_ci.toml", "-q"])
    example = tree / "cyclecli" / "model" / "data" / "example_excitations.toml"
    for integ in ("rk4", "etdrk4", "ros2", "radau"):
        cmds.append([sys.executable, "-m", "cyclecli", "simulate", "--excitations", str(example), "--integrator",
                     integ, "--out", str(run_dir / "out" / f"sim_{integ}"), "-q"])
    for c in cmds:
        print(f"[{tree.name}] {' '.join(c[2:])}", flush=True)
        r = subprocess.run(c, cwd=run_dir, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            print(r.stdout[-3000:], r.stderr[-3000:])
            raise SystemExit(f"command failed in {tree}: {c}")


def _arr_equal(a, b):
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind == "f":
        return np.array_equal(a.view(np.uint8 if a.dtype.itemsize == 1 else f"u{a.dtype.itemsize}"),
                              b.view(f"u{b.dtype.itemsize}")) or np.array_equal(a, b, equal_nan=True)
    if a.dtype == object:
        return all(x == y or (x != x and y != y) for x, y in zip(a.tolist(), b.tolist(), strict=True))
    return np.array_equal(a, b)


def _json_diff(a, b, where, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            key = str(k)
            if (IGNORED_KEY.search(key) and not DATA_KEY_OK.match(key)) or "/" in key or key.endswith("_utc"):
                continue
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'b' if k not in a else 'a'}")
                continue
            _json_diff(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: list length {len(a)} vs {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _json_diff(x, y, f"{where}[{i}]", out)
    elif isinstance(a, float) and isinstance(b, float):
        if not (a == b or (a != a and b != b)):
            out.append(f"{where}: {a!r} vs {b!r}")
    elif isinstance(a, str) and isinstance(b, str) and PATHLIKE.sub("<path>", a) == PATHLIKE.sub("<path>", b):
        return
    elif a != b:
        out.append(f"{where}: {str(a)[:80]!r} vs {str(b)[:80]!r}")


def _compare_file(pa, pb, rel, out):
    suf = pa.suffix.lower()
    if suf == ".parquet":
        ta, tb = pq.read_table(pa), pq.read_table(pb)
        if ta.schema.names != tb.schema.names:
            out.append(f"{rel}: columns differ {set(ta.schema.names) ^ set(tb.schema.names)}")
            return
        for name in ta.schema.names:
            ca, cb = ta[name].to_numpy(zero_copy_only=False), tb[name].to_numpy(zero_copy_only=False)
            if not _arr_equal(ca, cb):
                try:
                    d = float(np.nanmax(np.abs(ca.astype(float) - cb.astype(float))))
                except Exception:
                    d = float("nan")
                out.append(f"{rel}: column {name} differs (max |d| {d:.3g})")
        ma = json.loads((ta.schema.metadata or {}).get(b"cyclecli", b"{}"))
        mb = json.loads((tb.schema.metadata or {}).get(b"cyclecli", b"{}"))
        _json_diff(ma, mb, f"{rel}:meta", out)
    elif suf == ".json":
        _json_diff(json.loads(pa.read_text()), json.loads(pb.read_text()), rel, out)
    elif suf == ".png":
        if pa.read_bytes() != pb.read_bytes():
            out.append(f"{rel}: PNG bytes differ")
    elif suf == ".pdf":
        strip = re.compile(rb"/(CreationDate|ModDate) \(.*?\)")
        if strip.sub(b"", pa.read_bytes()) != strip.sub(b"", pb.read_bytes()):
            out.append(f"{rel}: PDF differs")
    elif suf in (".log",):
        return
    else:
        la, lb = pa.read_text(errors="replace").splitlines(), pb.read_text(errors="replace").splitlines()
        tre = re.compile(r"(\d+(\.\d+)? ?(s|min|ms)\b|\d{4}-\d\d-\d\dT?[\d:. ]*|/tmp/\S+|commit \w+"
                         r"|version \S+)")
        if len(la) != len(lb):
            out.append(f"{rel}: {len(la)} vs {len(lb)} lines")
        for i, (x, y) in enumerate(zip(la, lb, strict=False)):
            if x != y and tre.sub("", x) != tre.sub("", y):
                out.append(f"{rel}:{i + 1}: {x[:100]!r} vs {y[:100]!r}")
                break


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--a", required=True, help="commit or directory of the reference tree")
    ap.add_argument("--b", default=".")
    ap.add_argument("--keep", default=None, help="keep the run folders here")
    ap.add_argument("--skip-pipeline", action="store_true", help="only the four simulations")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="identical_")
    cleanup = []
    try:
        sides = []
        for label, spec in (("a", args.a), ("b", args.b)):
            tree, wt = _tree(spec, tmp)
            if wt:
                cleanup.append(wt)
            key = (spec if wt is not None else hashlib.sha1(str(tree).encode()).hexdigest()[:10])
            cache = Path("/tmp/identical_cache") / key
            cache.mkdir(parents=True, exist_ok=True)
            run_dir = Path(args.keep or tmp) / f"run_{label}"
            if run_dir.exists():
                shutil.rmtree(run_dir)
            run_dir.mkdir(parents=True)
            # a commit's outputs are kept and reused (the same commit gives the same files)
            stored = cache / ("out_sims" if args.skip_pipeline else "out_all")
            if wt is not None and (stored / "DONE").exists():
                print(f"[{spec}] reusing the stored outputs in {stored}", flush=True)
                sides.append(stored / "out")
                continue
            _run_side(tree, run_dir, cache, args.skip_pipeline)
            if wt is not None:
                if stored.exists():
                    shutil.rmtree(stored)
                shutil.copytree(run_dir / "out", stored / "out")
                (stored / "DONE").write_text("ok")
                sides.append(stored / "out")
            else:
                sides.append(run_dir / "out")
        fa = {p.relative_to(sides[0]) for p in sides[0].rglob("*") if p.is_file()}
        fb = {p.relative_to(sides[1]) for p in sides[1].rglob("*") if p.is_file()}
        out = []
        for rel in sorted(fa ^ fb):
            out.append(f"{rel}: only in {'a' if rel in fa else 'b'}")
        for rel in sorted(fa & fb):
            _compare_file(sides[0] / rel, sides[1] / rel, rel, out)
        print(f"compared {len(fa & fb)} files ({len(fa ^ fb)} in one side only)")
        for line in out:
            print("DIFF", line)
        print("IDENTICAL" if not out else f"{len(out)} DIFFERENCES")
        return 0 if not out else 1
    finally:
        for wt in cleanup:
            subprocess.run(["git", "-C", str(MAIN), "worktree", "remove", "--force", str(wt)], capture_output=True)
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
