"""The stage runner: content-hash skipping, --force, --only, atomic stages and resume."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cyclecli.errors import UserInputError
from cyclecli.pipeline.runner import Stage, load_state, run_stages, tree_hash


class Toy:
    """Two tiny stages: a = length of the input text (+ a parameter) ; b = a's number doubled."""

    def __init__(self, root: Path, *, offset=0):
        self.root = root
        self.calls = {"a": 0, "b": 0}
        self.resumes = []
        self.offset = offset
        self.fail_b = False
        self.input = root / "in.txt"
        if not self.input.exists():
            self.input.write_text("hello")

    def stages(self):
        out = self.root / "out"

        def run_a(d, resume):
            self.calls["a"] += 1
            (d / "a.txt").write_text(str(len(self.input.read_text()) + self.offset))

        def run_b(d, resume):
            self.calls["b"] += 1
            self.resumes.append(resume)
            (d / "b.partial.txt").write_text("started")
            if self.fail_b:
                raise RuntimeError("stage b crashed")
            (d / "b.txt").write_text(str(2 * int((out / "a" / "a.txt").read_text())))
            (d / "b.partial.txt").unlink()

        return [Stage("a", (self.input,), {"offset": self.offset}, out / "a", run_a),
                Stage("b", (out / "a",), {}, out / "b", run_b, produced_by={out / "a": "a"})]

    def run(self, **kw):
        res = run_stages(self.stages(), state_path=self.root / "out" / "state.json", **kw)
        return {o.key: o.status for o in res}


def test_second_run_skips_and_force_reruns(tmp_path):
    toy = Toy(tmp_path)
    assert toy.run() == {"a": "ran", "b": "ran"}
    assert (tmp_path / "out" / "b" / "b.txt").read_text() == "10"
    assert toy.run() == {"a": "skipped", "b": "skipped"}
    assert toy.calls == {"a": 1, "b": 1}
    assert toy.run(force=True) == {"a": "ran", "b": "ran"}
    assert toy.calls == {"a": 2, "b": 2}
    state = load_state(tmp_path / "out" / "state.json")
    assert set(state["stages"]) == {"a", "b"}
    assert state["stages"]["b"]["output_hash"] == tree_hash([tmp_path / "out" / "b"])[0]


def test_changed_parameter_reruns_downstream_only_if_its_input_changed(tmp_path):
    toy = Toy(tmp_path)
    toy.run()
    toy.offset = 1                       # a's output changes -> b must rerun
    assert toy.run() == {"a": "ran", "b": "ran"}
    assert (tmp_path / "out" / "b" / "b.txt").read_text() == "12"
    toy.input.write_text("HELLO")        # new content, same length: a reruns, its output is identical -> b skips
    assert toy.run() == {"a": "ran", "b": "skipped"}
    assert toy.calls == {"a": 3, "b": 2}


def test_edited_or_deleted_output_is_rebuilt(tmp_path):
    toy = Toy(tmp_path)
    toy.run()
    (tmp_path / "out" / "b" / "b.txt").write_text("tampered")
    assert toy.run() == {"a": "skipped", "b": "ran"}
    assert (tmp_path / "out" / "b" / "b.txt").read_text() == "10"
    import shutil
    shutil.rmtree(tmp_path / "out" / "a")
    assert toy.run() == {"a": "ran", "b": "skipped"}


def test_failed_stage_leaves_no_output_and_resumes(tmp_path):
    toy = Toy(tmp_path)
    toy.fail_b = True
    with pytest.raises(RuntimeError):
        toy.run()
    assert not (tmp_path / "out" / "b").exists()            # no half-written output folder
    assert (tmp_path / "out" / "b.partial" / "b.partial.txt").exists()
    assert "b" not in load_state(tmp_path / "out" / "state.json")["stages"]
    toy.fail_b = False
    assert toy.run() == {"a": "skipped", "b": "ran"}
    assert toy.resumes == [False, True]                      # same inputs: handed the partial folder
    assert not (tmp_path / "out" / "b.partial").exists()
    assert sorted(p.name for p in (tmp_path / "out" / "b").iterdir()) == ["b.txt"]


def test_partial_of_other_inputs_is_discarded(tmp_path):
    toy = Toy(tmp_path)
    toy.fail_b = True
    with pytest.raises(RuntimeError):
        toy.run()
    toy.fail_b = False
    toy.offset = 5
    toy.run()
    assert toy.resumes == [False, False]


def test_only_selects_and_needs_upstream_output(tmp_path):
    toy = Toy(tmp_path)
    with pytest.raises(UserInputError, match="run stage 'a' first"):
        toy.run(only="b")
    assert toy.run(only="a") == {"a": "ran"}
    assert toy.run(only="b") == {"b": "ran"}
    with pytest.raises(UserInputError, match="matches no stage"):
        toy.run(only="c")


def test_corrupt_state_file_is_a_user_error(tmp_path):
    toy = Toy(tmp_path)
    toy.run()
    (tmp_path / "out" / "state.json").write_text("{not json")
    with pytest.raises(UserInputError, match="state.json"):
        toy.run()
    (tmp_path / "out" / "state.json").write_text(json.dumps({"schema_version": 99, "stages": {}}))
    with pytest.raises(UserInputError, match="another version"):
        toy.run()


def test_dry_run_executes_nothing_and_predicts(tmp_path):
    toy = Toy(tmp_path)
    assert toy.run(dry_run=True) == {"a": "would run", "b": "would run"}   # b's input does not exist yet
    assert toy.calls == {"a": 0, "b": 0} and not (tmp_path / "out").exists()
    toy.run()
    assert toy.run(dry_run=True) == {"a": "skipped", "b": "skipped"}
    toy.offset = 3
    assert toy.run(dry_run=True) == {"a": "would run", "b": "would run"}
    assert toy.calls == {"a": 1, "b": 1}


def test_a_claimed_output_or_stage_folder_refuses_the_run_and_a_killed_holder_leaves_none(tmp_path):
    import signal

    from fixtures_claim import held_by_another_process, snapshot

    from cyclecli.claim import FolderBusy, lock_path

    toy = Toy(tmp_path)
    with held_by_another_process(tmp_path / "out") as holder:    # another pipeline into this output folder
        with pytest.raises(FolderBusy, match=f"pid {holder.pid}"):
            toy.run()
        holder.send_signal(signal.SIGKILL)                         # killed: the kernel drops its claim
        holder.wait()
        assert lock_path(tmp_path / "out").exists()
        assert toy.run() == {"a": "ran", "b": "ran"}
    assert not lock_path(tmp_path / "out").exists() and not lock_path(tmp_path / "out" / "b").exists()
    toy.offset = 1
    with held_by_another_process(tmp_path / "out" / "b") as holder:   # e.g. a command writing into stage b
        before = snapshot(tmp_path / "out" / "b")
        with pytest.raises(FolderBusy, match=f"pid {holder.pid}"):
            toy.run()
        assert snapshot(tmp_path / "out" / "b") == before and toy.calls == {"a": 2, "b": 1}
    assert toy.run() == {"a": "skipped", "b": "ran"}
