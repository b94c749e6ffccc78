"""The endpoint's worker threads (mtrr_kg/web/workers.py): an executor whose unfinished jobs never
hold the process up at exit."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from concurrent.futures import CancelledError

import pytest

from mtrr_kg.web.workers import QueryWorkers
from tests.conftest import REPO


def test_a_job_still_running_does_not_keep_the_process_from_exiting() -> None:
    # As a query the engine cannot interrupt: the interpreter must still exit at once.
    program = (
        "import time\n"
        "from mtrr_kg.web.workers import QueryWorkers\n"
        "w = QueryWorkers(2, 'q')\n"
        "w.submit(time.sleep, 120)\n"
        "time.sleep(0.2)\n"
        "w.shutdown(wait=False, cancel_futures=True)\n"
        "print('leaving')\n"
    )
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", program], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "leaving"
    assert time.monotonic() - started < 30  # not the 120 s of the job


def test_results_and_errors_reach_the_caller_on_at_most_max_workers_threads() -> None:
    workers = QueryWorkers(2, "q")
    names: set[str] = set()
    gate = threading.Event()

    def job(k: int) -> int:
        names.add(threading.current_thread().name)
        gate.wait(5)
        return k * k

    futures = [workers.submit(job, k) for k in range(6)]
    gate.set()
    assert [f.result(5) for f in futures] == [k * k for k in range(6)]
    assert names <= {"q_0", "q_1"}
    with pytest.raises(ZeroDivisionError):
        workers.submit(lambda: 1 / 0).result(5)
    workers.shutdown()


def test_an_idle_worker_is_reused_and_the_initializer_runs_once_per_thread() -> None:
    started: list[str] = []
    workers = QueryWorkers(4, "q", initializer=lambda: started.append(threading.current_thread().name))
    for _ in range(5):
        workers.submit(time.sleep, 0).result(5)
        time.sleep(0.01)  # the worker is back to idle before the next job
    workers.shutdown()
    assert started == ["q_0"]


def test_shutdown_cancels_what_has_not_started_and_refuses_new_jobs() -> None:
    workers = QueryWorkers(1, "q")
    gate = threading.Event()
    running = workers.submit(gate.wait, 5)
    queued = workers.submit(lambda: "never")
    time.sleep(0.05)
    workers.shutdown(wait=False, cancel_futures=True)
    gate.set()
    assert running.result(5) is True
    with pytest.raises(CancelledError):
        queued.result(5)
    with pytest.raises(RuntimeError, match="shut down"):
        workers.submit(lambda: None)
