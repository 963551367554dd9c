"""Run a snippet of hostile code in a child process with an address-space limit and a timeout.

A crash (abort, SIGBUS, panic across the binding), a hang or a runaway allocation in the child cannot take the test
session down with it: the parent sees the signal, the timeout or the MemoryError and reports what the snippet did.
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import signal
import subprocess
import sys
import textwrap

MARK = "@@GUARDED@@"

_PRELUDE = """
import faulthandler, json, sys, traceback
faulthandler.enable()
faulthandler.dump_traceback_later({dump_after}, exit=False)
try:
{body}
    _res = {{"raised": None}}
except BaseException as _e:  # the snippet's outcome, whatever it is
    _res = {{"raised": type(_e).__name__, "message": str(_e), "traceback": traceback.format_exc()}}
sys.stdout.write("\\n{mark}" + json.dumps(_res) + "\\n")
"""


@dataclasses.dataclass
class Outcome:
    """What the child did: ``raised`` is the exception class name (None when it returned), ``signal`` the signal
    that killed it (None when it exited), ``timed_out`` when it was killed at the time limit."""

    raised: str | None
    message: str
    returncode: int | None
    timed_out: bool
    stdout: str
    stderr: str

    @property
    def signal(self) -> int | None:
        return -self.returncode if self.returncode is not None and self.returncode < 0 else None

    def describe(self) -> str:
        if self.timed_out:
            return f"timed out\n{self.stderr[-3000:]}"
        if self.signal is not None:
            return f"killed by signal {signal.Signals(self.signal).name}\n{self.stderr[-3000:]}"
        if self.raised is None and self.returncode != 0:
            return f"exited with code {self.returncode} without a result\n{self.stderr[-3000:]}"
        return f"raised {self.raised}: {self.message}" if self.raised else "returned normally"


def _limit(mem_bytes: int):
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (mem_bytes, mem_bytes))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    return apply


def run_guarded(code: str, *, timeout: float = 60.0, mem_bytes: int = 3 << 30, cwd: str | None = None,
                threads: int = 2) -> Outcome:
    """Execute ``code`` (a Python snippet) in a fresh interpreter limited to ``mem_bytes`` of address space and
    ``timeout`` seconds of wall time; returns its :class:`Outcome`."""
    body = textwrap.indent(textwrap.dedent(code).strip() or "pass", "    ")
    src = _PRELUDE.format(body=body, mark=MARK, dump_after=max(1.0, timeout - 3.0))
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               PYTHONFAULTHANDLER="1")
    try:
        p = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True, timeout=timeout,
                           preexec_fn=_limit(mem_bytes), env=env, cwd=cwd)
    except subprocess.TimeoutExpired as exc:
        err = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
        return Outcome(None, "", None, True, "", err)
    raised, message = None, ""
    for line in p.stdout.splitlines():
        if line.startswith(MARK):
            res = json.loads(line[len(MARK):])
            raised, message = res["raised"], res.get("message", "")
            if raised:
                message = message or res.get("traceback", "")
            return Outcome(raised, message, p.returncode, False, p.stdout, p.stderr)
    return Outcome(None, "", p.returncode, False, p.stdout, p.stderr)


_MANY = """
import faulthandler, json, sys, traceback
faulthandler.enable()
faulthandler.dump_traceback_later({dump_after}, exit=False)
{setup}
_cases = json.loads({cases!r})
for _key, _code in _cases.items():
    try:
        exec(_code, dict(globals()))
        _res = {{"raised": None}}
    except BaseException as _e:
        _res = {{"raised": type(_e).__name__, "message": str(_e) or traceback.format_exc()}}
    sys.stdout.write("\\n{mark}" + json.dumps([_key, _res]) + "\\n")
    sys.stdout.flush()
"""


def run_guarded_many(cases: dict[str, str], *, setup: str = "", timeout: float = 60.0, mem_bytes: int = 3 << 30,
                     cwd: str | None = None, threads: int = 2) -> dict[str, Outcome]:
    """Run each snippet of ``cases`` (after the shared ``setup``) in ONE child process, one after the other, under
    the limits of :func:`run_guarded`; returns an :class:`Outcome` per case. Cases the child never finished
    (it hung, was killed or crashed on one of them) get the child's fate."""
    import json as _json

    src = _MANY.format(dump_after=max(1.0, timeout - 3.0), setup=textwrap.dedent(setup),
                       cases=_json.dumps(cases), mark=MARK)
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    timed_out, rc = False, None
    try:
        p = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True, timeout=timeout,
                           preexec_fn=_limit(mem_bytes), env=env, cwd=cwd)
        stdout, stderr, rc = p.stdout, p.stderr, p.returncode
    except subprocess.TimeoutExpired as exc:
        timed_out = True
        stdout = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        stderr = exc.stderr.decode(errors="replace") if isinstance(exc.stderr, bytes) else (exc.stderr or "")
    done: dict[str, Outcome] = {}
    for line in stdout.splitlines():
        if line.startswith(MARK):
            key, res = _json.loads(line[len(MARK):])
            done[key] = Outcome(res["raised"], res.get("message", ""), 0, False, "", "")
    fate = Outcome(None, "", rc, timed_out, stdout, stderr)
    if not timed_out and rc == 0 and len(done) < len(cases):
        fate = Outcome(None, "setup failed", 1, False, stdout, stderr)
    return {k: done.get(k, fate) for k in cases}


def assert_clean_error(out: Outcome, *names: str, kinds=("ValueError", "TypeError")) -> None:
    """The child raised one of ``kinds`` (ValueError/TypeError by default) whose message names every of ``names``."""
    assert out.raised in kinds, out.describe()
    for n in names:
        assert n in out.message, f"message does not name {n!r}: {out.message}"
