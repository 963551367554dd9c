"""The fit batch in subprocesses: the same data give bit-identical rows whatever the thread count (one rayon task
per fit, a fixed order of every sum; RAYON_NUM_THREADS=1 and 2, every number of every row compared), and Ctrl-C
stops a running batch."""

import os
import subprocess
import sys
from pathlib import Path

SCRIPT = r"""
import hashlib, sys
import numpy as np
sys.path.insert(0, {tests!r})
from ident_synth import TRUTHS, chirp_flight
from quadhinf.ident import fit_tf

flights = [chirp_flight(TRUTHS[k], seed=i, periods=1, period_s=20.0, fs=200.0)
           for i, k in enumerate(("3p", "4p1z", "2p", "3p"))]
table = fit_tf(flights, poles=[2, 3, 4], zeros=[0, 1])
h = hashlib.sha256()
for r in table.rows:
    for key in sorted(r):
        v = r[key]
        if key == "model":
            v = None if v is None else np.concatenate([np.ravel(v.num[0][0]), np.ravel(v.den[0][0])])
        h.update(key.encode())
        h.update(np.asarray(v).tobytes() if isinstance(v, (np.ndarray, float, int)) else repr(v).encode())
print(len(table.rows), h.hexdigest())
"""


def _run(threads: int) -> str:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    code = SCRIPT.format(tests=str(Path(__file__).resolve().parent))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_rows_are_bit_identical_on_one_and_two_threads():
    one, two = _run(1), _run(2)
    assert one.split()[0] == "24"
    assert one == two


INTERRUPT = r"""
import os, signal, sys, threading, traceback
from quadhinf.datasets import paper_flights
from quadhinf.ident import fit_tf

flights = paper_flights("pitch") + paper_flights("roll")
# a shell starts background jobs (CI) with SIGINT ignored, inherited here: install Python's own handler
signal.signal(signal.SIGINT, signal.default_int_handler)
threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
try:
    fit_tf(flights)
except KeyboardInterrupt as exc:
    print("raised in:", traceback.extract_tb(exc.__traceback__)[-1].line)
else:
    print("not interrupted")
"""


def test_ctrl_c_interrupts_a_fit_batch():
    # The KeyboardInterrupt comes out of the core call itself (the batch checks for Ctrl-C between its fits),
    # not from the next Python line once the whole campaign has been fitted.
    out = subprocess.run([sys.executable, "-c", INTERRUPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "raised in:" in out.stdout and "_core.ident_identify" in out.stdout, out.stdout
