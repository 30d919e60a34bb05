"""The messages between grading processes: frozen dataclasses through JSON, shape checked."""

from __future__ import annotations

import json
import socket

import pytest

from autograder.judge import messages
from autograder.judge.messages import (
    CallOutcome,
    CellError,
    CellRecord,
    CellsRan,
    JobCell,
    JudgeJob,
    JudgeVerdict,
    MessageError,
    NameInfo,
    NameValues,
    SandboxJob,
    dump,
    load,
)
from autograder.sandbox.limits import Limits
from autograder.sandbox.wire import receive, send, send_msg


def _through_json(message):
    return json.loads(json.dumps(dump(message)))


def _job(**kw) -> JudgeJob:
    base = dict(
        setup_cells=(JobCell(0, "import numpy as np", "setup"),),
        student_cells=(
            JobCell(0, "import numpy as np", "setup", count=1),
            JobCell(3, "def f(x):\n    return x", "student", count=2),
        ),
        test_cells=(JobCell(4, "report.score()", "test", grade_id="f__visible", exercise="f"),),
        limits=Limits(wall_seconds=30.0, memory_bytes=2**30),
        zygote="/tmp/z/sock",
        files=None,
        scratch="/tmp/s",
        cell_timeout=60.0,
        allow={"f": ("course_lib.mdp.bellman_backup",)},
    )
    base.update(kw)
    return JudgeJob(**base)


def test_a_job_comes_back_equal():
    job = _job()
    assert load(JudgeJob, _through_json(job)) == job


def test_a_verdict_gets_its_integer_keys_and_tuples_back():
    verdict = JudgeVerdict(
        test_outputs={4: ({"output_type": "stream", "name": "stdout", "text": "ok\n"},)},
        student_outputs={3: CellRecord(3, stdout="hi\n", error=CellError("ValueError", "no"))},
        cell_seconds={4: (0.25, 5.0)},
        deaths={"f": ("it used more than 3 GiB",)},
        bad_cells={3: "it never ended"},
        timing={"f__visible": (0.1, 0.2)},
    )
    back = load(JudgeVerdict, _through_json(verdict))
    assert back == verdict
    assert list(back.cell_seconds) == [4] and isinstance(back.cell_seconds[4], tuple)


@pytest.mark.parametrize(
    ("mutate", "where"),
    [
        (lambda d: d.update(extra=1), "unknown field"),
        (lambda d: d.update(scratch=3), "JudgeJob.scratch: expected str"),
        (lambda d: d["limits"].update(wall_seconds="x"), "JudgeJob.limits.wall_seconds"),
        (lambda d: d["test_cells"][0].update(index="4"), "JudgeJob.test_cells[0].index"),
        (lambda d: d.update(allow={"f": "course_lib.x"}), "JudgeJob.allow"),
        (lambda d: d.pop("zygote"), "JudgeJob"),
    ],
)
def test_a_malformed_job_is_refused_with_where(mutate, where):
    data = _through_json(_job())
    mutate(data)
    with pytest.raises(MessageError, match=where.replace("[", r"\[").replace("]", r"\]")):
        load(JudgeJob, data)


def test_a_bool_is_not_a_number_and_keys_must_be_integers():
    data = _through_json(JudgeVerdict(test_outputs={}, cell_seconds={1: (0.1, 1.0)}))
    data["cell_seconds"]["1"] = [True, 1.0]
    with pytest.raises(MessageError, match="expected a number"):
        load(JudgeVerdict, data)
    data = _through_json(JudgeVerdict(test_outputs={}))
    data["bad_cells"] = {"x": "why"}
    with pytest.raises(MessageError, match="not an integer"):
        load(JudgeVerdict, data)


def _sandbox_messages():
    cells = _job().student_cells
    return [
        SandboxJob(
            cells, ("course_lib.mdp.value_iteration",), (), "f", "/c", "/w", ("/usr/",), 60.0, 1000
        ),
        CellsRan((CellRecord(3, stdout="x"), CellRecord(5, skipped=True)), events=("opened /x",)),
        NameValues({"f": NameInfo("callable", stub=True), "x": NameInfo("value", {"t": "none"})}),
        CallOutcome("error", describe="ValueError: no", type="ValueError", stderr="warn"),
    ]


@pytest.mark.parametrize("message", _sandbox_messages(), ids=lambda m: type(m).__name__)
def test_every_sandbox_message_crosses_a_socket_equal(message):
    a, b = socket.socketpair()
    with a, b:
        send(a, message, [b"blob"])
        back, blobs = receive(b, type(message))
    assert back == message and blobs == [b"blob"]


def test_a_message_of_another_kind_or_shape_is_refused():
    a, b = socket.socketpair()
    with a, b:
        send(a, CellsRan(()))
        with pytest.raises(MessageError, match="expected NameValues, got 'CellsRan'"):
            receive(b, NameValues)
        send_msg(a, {"op": "result", "outcome": "ok"})  # the old dict protocol
        with pytest.raises(MessageError, match="expected CallOutcome, got 'result'"):
            receive(b, messages.CallOutcome)
        send_msg(a, {"op": "CallOutcome", "body": {"outcome": 1}})
        with pytest.raises(MessageError, match="CallOutcome.outcome: expected str"):
            receive(b, CallOutcome)
