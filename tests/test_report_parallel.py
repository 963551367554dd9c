"""quadhinf.report.parallel: worker processes give the same results as the calling process, and a worker that cannot
do a task hands it back."""

import os
import pickle
import subprocess
import sys

import control as ct
import numpy as np
import pytest
from quadhinf.report import parallel


@pytest.fixture(scope="module")
def worker():
    w = parallel.workers(1)
    assert w, "no worker process could be started"
    return w[0]


def test_statespace_round_trip_keeps_everything():
    sys_ = ct.ss(ct.tf([2.0, 1.0], [1.0, 3.0, 2.0]), name="plant")
    back = pickle.loads(parallel.dumps({"a": sys_, "same": sys_}))
    assert back["a"] is back["same"]  # sharing is kept
    assert back["a"].name == "plant" and back["a"].input_labels == sys_.input_labels
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(back["a"], m), getattr(sys_, m))
    x, u = np.array([0.3, -0.2]), np.array([0.7])
    # the update and output functions python-control attaches are rebuilt on the loaded object
    np.testing.assert_array_equal(back["a"].updfcn(0.0, x, u, {}), sys_.updfcn(0.0, x, u, {}))
    np.testing.assert_array_equal(back["a"].outfcn(0.0, x, u, {}), sys_.outfcn(0.0, x, u, {}))
    t = np.linspace(0, 1, 50)
    np.testing.assert_array_equal(ct.forced_response(back["a"], t, np.ones_like(t)).outputs,
                                  ct.forced_response(sys_, t, np.ones_like(t)).outputs)


def test_queue_shares_items_between_here_and_the_worker(worker):
    items = list(range(12))
    res = parallel.run_queue(items, lambda i: (i, os.getpid()), lambda w, i: (i, w.call("os:getpid")), [worker])
    assert sorted(res) == items and all(res[i][0] == i for i in items)
    pids = {pid for _, pid in res.values()}
    assert os.getpid() in pids and worker.proc.pid in pids


def test_a_task_failing_in_the_worker_is_done_here(worker):
    told = []
    res = parallel.run_queue([1, 2, 3], lambda i: ("here", i), lambda w, i: w.call("os:no_such_function"), [worker],
                             on_worker_error=lambda item, exc: told.append((item, type(exc).__name__)))
    assert res == {i: ("here", i) for i in (1, 2, 3)}
    assert told and all(name == "TaskError" for _, name in told)
    assert worker.call("os:getpid") == worker.proc.pid  # the worker is still up


def test_a_dead_worker_is_replaced_and_its_item_done_here():
    w = parallel.workers(1)[0]
    w.proc.kill()
    w.proc.wait()
    res = parallel.run_queue(["x"], lambda i: "here", lambda w_, i: w_.call("os:getpid"), [w])
    assert res == {"x": "here"}
    fresh = parallel.workers(1)[0]
    assert fresh is not w and fresh.call("os:getpid") == fresh.proc.pid


def test_jobs_is_checked():
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="jobs"):
            parallel.check_jobs(bad)
    assert parallel.check_jobs(None) in (1, 2)


def test_the_default_follows_the_idle_cpu():
    snap = parallel.cpu_snapshot()
    if snap is None:
        pytest.skip("no /proc/stat on this system")
    idle, total = snap
    assert 0 <= idle <= total
    if parallel._cpus() < 2:
        assert parallel.default_jobs(snap) == 1
        return
    # as if the machine had been idle, or fully busy, for a long time since the snapshot
    assert parallel.default_jobs((idle - 10**9, total - 10**9)) == 2
    assert parallel.default_jobs((idle, total - 10**9)) == 1


def test_importing_it_loads_no_pipeline():
    code = ("import sys, quadhinf.report.parallel; "
            "print(sorted(m for m in sys.modules if m.startswith(('quadhinf.', 'control', 'matplotlib'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    for heavy in ("'quadhinf.report.pipeline'", "'control'", "'matplotlib'"):
        assert heavy not in out, out


FORKED = """
import os, sys
from quadhinf.report import parallel, pipeline
w = parallel.workers(1, start="fork")[0]
assert isinstance(w.proc, parallel._Forked), type(w.proc)
assert w.call("os:getpid") == w.proc.pid != os.getpid()
cfg = pipeline.make_config("pitch", mc_runs=20, nl_flights=0, musyn=False)
there, rec_there = w.call("quadhinf.report.pipeline:run_part", cfg, "pitch", "printed", verbose=False)
here, rec_here = pipeline.run_part(cfg, "pitch", "printed", verbose=False)
timing = ("seconds", "runs_per_s")
strip = lambda n: {k: v for k, v in n.items() if not any(t in k for t in timing)}
assert strip(there.numbers) == strip(here.numbers) and len(there.numbers) > 50
assert [r.key for r in rec_there] == [r.key for r in rec_here] and {r.pid for r in rec_there} == {w.proc.pid}
parallel.shutdown()
assert w.proc.poll() == 0, w.proc.poll()
print("ok")
"""


def test_a_forked_worker_computes_what_this_process_does():
    # in a fresh interpreter: forking is only for a process whose Rust thread pool has not started
    out = subprocess.run([sys.executable, "-c", FORKED], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-3000:]
