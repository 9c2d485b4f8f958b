"""The fail-fast process pool (memorytalker.utils.processes): a worker that dies ends the
map within seconds, naming the item it held, and no worker is left behind."""

from __future__ import annotations

import multiprocessing
import time

import pytest

from memorytalker.errors import WorkerError
from memorytalker.testing import worker_task
from memorytalker.utils.processes import describe_exit, process_map


def test_results_in_item_order_from_several_processes():
    items = [("ok", 0.3 if i % 2 else 0.0) for i in range(6)]
    seen = []
    out = process_map(worker_task, items, 2, on_result=lambda i, r: seen.append(i))
    assert len(out) == 6 and len(set(out)) == 2          # two worker processes did the work
    assert sorted(seen) == list(range(6))
    assert multiprocessing.active_children() == []


def test_serial_when_one_worker():
    assert process_map(worker_task, [("ok", 0.0)] * 3, 1) == [multiprocessing.current_process().name] * 3


@pytest.mark.parametrize("how,said", [("SIGSEGV", "was killed by SIGSEGV"), ("SIGKILL", "was killed by SIGKILL"),
                                      ("exit", "exited with status 3")])
def test_a_dying_worker_ends_the_map_at_once_naming_its_item(how, said):
    # item 2 dies; the other worker is busy with a long item and must be stopped, not awaited
    items = [("ok", 0.0), ("ok", 30.0), (how, 0.2), ("ok", 0.0)]
    t0 = time.monotonic()
    with pytest.raises(WorkerError) as err:
        process_map(worker_task, items, 2, describe=lambda it: f"item {items.index(it)}")
    assert time.monotonic() - t0 < 20                    # not the 30 s of the busy worker
    msg = str(err.value)
    assert "item 2" in msg and said in msg and "\n" not in msg
    assert multiprocessing.active_children() == []


def test_an_exception_in_a_worker_is_raised_unchanged():
    with pytest.raises(ValueError, match="bad item"):
        process_map(worker_task, [("ok", 0.0), ("raise", 0.0), ("ok", 0.0)], 2)
    assert multiprocessing.active_children() == []


def test_describe_exit():
    assert describe_exit(-11) == "was killed by SIGSEGV" and describe_exit(0) == "exited with status 0"
