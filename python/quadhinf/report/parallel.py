"""Worker processes for the independent parts of ``quadhinf reproduce``.

The two axes, and on each axis the identified and the printed design track, share no data, and neither do the
report's figures: each is a task that a worker process computes exactly as the calling process would, returning
its result pickled. Processes, not threads: most of the design work is Python (python-control) that holds the GIL.
A fresh interpreter (``python -c``), not ``fork``: the Rust core's thread pool does not survive a fork, and
``multiprocessing``'s spawn would re-run the caller's main script. The worker is started before the caller's own
heavy imports when possible (:func:`prestart`), so its start-up overlaps them.

This module imports only the standard library at load time, so starting a worker costs the caller nothing.
"""

from __future__ import annotations

import atexit
import collections
import importlib
import os
import pathlib
import pickle
import select
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from typing import Any

#: A worker with no task for this long (s) exits; the next caller starts another.
IDLE_SECONDS = 120.0

_BOOT = ("import sys; sys.path.insert(0, sys.argv[1]); "
         "from quadhinf.report.parallel import _serve; _serve()")


class WorkerError(RuntimeError):
    """The worker process died, or could not be started, before answering."""


class TaskError(RuntimeError):
    """The task raised in the worker process (the message holds its traceback)."""


def cpu_snapshot() -> tuple[int, int] | None:
    """(idle, total) CPU time of the whole machine so far, in clock ticks (Linux ``/proc/stat``), or None."""
    try:
        with open("/proc/stat") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (fields[3] + fields[4], sum(fields[:8])) if len(fields) >= 8 else None


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def default_jobs(since: tuple[int, int] | None = None) -> int:
    """Processes to use by default: two when the machine has a CPU to spare for the second one, else one.

    With ``since`` (a :func:`cpu_snapshot` taken a moment ago, e.g. before the caller's imports) "to spare" means
    at least half a CPU was idle in between; else the 1-minute load average is below ``CPUs - 0.5``. On a
    saturated machine a second process gets no CPU of its own and only adds its overhead (measured: 20 % longer
    at load 7 on 2 CPUs); the results are the same either way."""
    n = _cpus()
    if n < 2:
        return 1
    now = cpu_snapshot() if since is not None else None
    if now is not None and now[1] > since[1]:
        idle_cpus = (os.cpu_count() or n) * (now[0] - since[0]) / (now[1] - since[1])
        return 2 if idle_cpus >= 0.5 else 1
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return 2
    return 2 if load < n - 0.5 else 1


def check_jobs(jobs, since: tuple[int, int] | None = None) -> int:
    """``jobs`` (None: :func:`default_jobs` ``(since)``) as a positive int; ``ValueError`` naming it otherwise."""
    if jobs is None:
        return default_jobs(since)
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer (processes), got {jobs!r}")
    return jobs


# ----------------------------------------------------------------------------------------------------------
# pickling: python-control's StateSpace keeps two lambdas (its update and output functions), rebuilt on load


def _statespace_type():
    control = sys.modules.get("control")
    return getattr(control, "StateSpace", None) if control is not None else None


_SS_FUNCS = ("updfcn", "outfcn")


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj):
        ss = _statespace_type()
        if ss is not None and isinstance(obj, ss):
            state = {k: v for k, v in obj.__dict__.items() if k not in _SS_FUNCS}
            had = tuple(k for k in _SS_FUNCS if k in obj.__dict__)
            return _new_object, (type(obj),), (state, had), None, None, _set_statespace_state
        return NotImplemented


def _new_object(cls):
    return cls.__new__(cls)


def _set_statespace_state(obj, state) -> None:
    import numpy as np

    values, had = state
    obj.__dict__.update(values)
    # the same functions python-control's StateSpace.__init__ attaches
    if "updfcn" in had:
        obj.updfcn = lambda t, x, u, params: obj.A @ np.atleast_1d(x) + obj.B @ np.atleast_1d(u)
    if "outfcn" in had:
        obj.outfcn = lambda t, x, u, params: obj.C @ np.atleast_1d(x) + obj.D @ np.atleast_1d(u)


def dumps(obj) -> bytes:
    """Pickle ``obj``, python-control state-space models included."""
    import io

    buf = io.BytesIO()
    _Pickler(buf, protocol=pickle.HIGHEST_PROTOCOL).dump(obj)
    return buf.getvalue()


def _send(fh, obj) -> None:
    data = dumps(obj)  # whole before any byte is written, so a pickling error leaves the pipe clean
    fh.write(struct.pack("<Q", len(data)))
    fh.write(data)
    fh.flush()


def _read_exact(fh, n: int) -> bytes:
    parts, got = [], 0
    while got < n:
        chunk = fh.read(n - got)
        if not chunk:
            raise EOFError("pipe closed")
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _recv(fh):
    (n,) = struct.unpack("<Q", _read_exact(fh, 8))
    return pickle.loads(_read_exact(fh, n))


def _resolve(name: str) -> Callable:
    module, _, attr = name.partition(":")
    return getattr(importlib.import_module(module), attr)


# ----------------------------------------------------------------------------------------------------------
# the worker side


class _LineSender:
    """A text stream whose lines go back to the caller as log messages."""

    def __init__(self, out):
        self.out, self.buf = out, ""

    def write(self, s: str) -> int:
        self.buf += s
        while "\n" in self.buf:
            line, self.buf = self.buf.split("\n", 1)
            _send(self.out, ("log", line))
        return len(s)

    def flush(self) -> None:
        pass


def _serve(inp=None, out=None) -> None:
    """Worker main loop: answer ``("call", name, args, kwargs)`` messages until the input closes or idles out.

    A spawned worker talks over its stdin and stdout, a forked one over the pipes it is given."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the caller handles it
    if out is None:
        out = os.fdopen(os.dup(1), "wb")
    if inp is None:
        inp = sys.stdin.buffer
    os.dup2(2, 1)  # anything printed to stdout (Python or native code) goes to stderr, never into the protocol
    sys.stdout = sys.stderr
    # the modules every task needs, loaded while the caller is busy with its own imports (a forked worker has them)
    importlib.import_module("quadhinf.report.pipeline")
    _send(out, ("ready", time.process_time()))
    while True:
        if os.name == "posix":  # select() takes pipes only there; elsewhere the worker waits without a limit
            ready, _, _ = select.select([inp], [], [], IDLE_SECONDS)
            if not ready:
                return
        try:
            _, name, args, kwargs = _recv(inp)
        except EOFError:
            return
        try:
            if kwargs.pop("_log", False):
                kwargs["stream"] = _LineSender(out)
            answer = dumps(("done", _resolve(name)(*args, **kwargs), time.process_time()))
        except BaseException:  # reported to the caller, which decides; the worker stays up for the next task
            answer = dumps(("error", traceback.format_exc(), time.process_time()))
        out.write(struct.pack("<Q", len(answer)))
        out.write(answer)
        out.flush()


class _Forked:
    """A worker forked from the caller (``os.fork``), with the part of ``subprocess.Popen``'s interface
    :class:`Worker` uses. Forking skips the worker's own imports (about 2 s of CPU), but it is safe only before
    the Rust core's thread pool has started in the caller (its threads do not survive a fork): the command line
    forks right after its imports."""

    def __init__(self):
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the worker: never returns into the caller's code
            code = 1
            try:
                os.close(to_w)
                os.close(from_r)
                for w in _POOL:  # the other workers' pipes: holding them would hide those workers' end of input
                    for fh in (w.proc.stdin, w.proc.stdout):
                        os.close(fh.fileno())
                _POOL.clear()
                _serve(os.fdopen(to_r, "rb"), os.fdopen(from_w, "wb"))
                code = 0
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(code)
        os.close(to_r)
        os.close(from_w)
        self.pid = pid
        self.stdin = os.fdopen(to_w, "wb")
        self.stdout = os.fdopen(from_r, "rb")
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                self.returncode = -1
            else:
                if pid:
                    self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        end = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if end is not None and time.monotonic() > end:
                raise subprocess.TimeoutExpired(f"worker {self.pid}", timeout)
            time.sleep(0.01)
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


# ----------------------------------------------------------------------------------------------------------
# the caller side


class Worker:
    """One worker process. :meth:`call` runs ``module:function`` there and returns its result."""

    def __init__(self, start: str = "spawn"):
        """``start`` "spawn" (a fresh interpreter: always safe) or "fork" (see :class:`_Forked`)."""
        import quadhinf

        root = str(pathlib.Path(quadhinf.__file__).resolve().parents[1])  # this very quadhinf, whatever sys.path
        try:
            if start == "fork" and hasattr(os, "fork"):
                self.proc = _Forked()
            else:
                self.proc = subprocess.Popen([sys.executable, "-c", _BOOT, root], stdin=subprocess.PIPE,
                                             stdout=subprocess.PIPE, close_fds=True)
        except OSError as exc:
            raise WorkerError(f"could not start a worker process: {exc}") from exc
        self.ready = False
        #: CPU time (s) the worker has used so far, as of its last answer.
        self.cpu_seconds = 0.0
        self.lock = threading.Lock()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def _answer(self, on_log: Callable[[str], None] | None):
        while True:
            try:
                (n,) = struct.unpack("<Q", _read_exact(self.proc.stdout, 8))
                data = _read_exact(self.proc.stdout, n)
            except (EOFError, OSError, struct.error) as exc:
                raise WorkerError(f"worker process exited (status {self.proc.poll()}): {exc}") from None
            try:
                msg = pickle.loads(data)
            except Exception as exc:  # the message was read whole: the worker can go on
                raise TaskError(f"the worker's answer could not be loaded here: {exc!r}") from exc
            if msg[0] == "log":
                if on_log is not None:
                    on_log(msg[1])
                continue
            return msg

    def call(self, name: str, *args, on_log: Callable[[str], None] | None = None, **kwargs) -> Any:
        """Run ``name`` ("module:function") in the worker with ``args``/``kwargs``. With ``on_log`` the function
        gets a ``stream`` keyword whose lines arrive at ``on_log``. A function that raised (or whose result cannot
        be loaded here) raises :class:`TaskError`, with its traceback; a dead worker :class:`WorkerError`."""
        with self.lock:
            if not self.ready:
                kind, self.cpu_seconds = self._answer(None)
                self.ready = True
            if on_log is not None:
                kwargs["_log"] = True
            try:
                _send(self.proc.stdin, ("call", name, args, kwargs))
            except OSError as exc:
                raise WorkerError(f"worker process exited (status {self.proc.poll()}): {exc}") from None
            kind, value, self.cpu_seconds = self._answer(on_log)
        if kind == "error":
            raise TaskError(f"{name} failed in the worker process:\n{value}")
        return value

    def close(self) -> None:
        """Stop the worker: at once when it is busy with a task (the caller gave up on it), else when it has read
        the end of its input."""
        if self.lock.acquire(blocking=False):
            self.lock.release()
        elif self.proc.poll() is None:
            self.proc.kill()
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for fh in (self.proc.stdin, self.proc.stdout):
            try:
                fh.close()
            except OSError:
                pass


_POOL: list[Worker] = []
_POOL_LOCK = threading.Lock()


def prestart(jobs: int | None = None, *, start: str = "spawn") -> None:
    """Start the workers ``jobs`` processes need (``jobs - 1``) now: spawned ones start up while the caller does
    its own imports; ``start="fork"`` copies the caller, imports and all, and is only for a caller that has not
    run the Rust core's parallel code yet (:class:`_Forked`)."""
    if start not in ("spawn", "fork"):
        raise ValueError(f"start must be 'spawn' or 'fork', got {start!r}")
    workers(check_jobs(jobs) - 1, start=start)


def workers(n: int, *, start: str = "spawn") -> list[Worker]:
    """Up to ``n`` live workers (started as needed, by ``start``; an idle-exited one is replaced). Fewer when they
    cannot be started: the caller then does the work itself."""
    with _POOL_LOCK:
        for w in [w for w in _POOL if not w.alive()]:
            w.close()
            _POOL.remove(w)
        while len(_POOL) < n:
            try:
                _POOL.append(Worker(start))
            except WorkerError:
                break
        return list(_POOL[:n])


def shutdown() -> None:
    """Stop every worker (also run at interpreter exit)."""
    with _POOL_LOCK:
        while _POOL:
            _POOL.pop().close()


atexit.register(shutdown)


def run_queue(items: Iterable, local: Callable[[Any], Any], remote: Callable[[Worker, Any], Any],
              pool: list[Worker], *, on_worker_error: Callable[[Any, Exception], None] | None = None) -> dict:
    """Results of every item, by item: the calling thread runs ``local(item)`` and each worker of ``pool``
    (one thread each) ``remote(worker, item)``, all taking items in order as they become free. An item the worker
    could not do (it died, or the task raised there) is done here instead, and ``on_worker_error`` is told; a
    worker that died takes no more items. Results do not depend on who computed them."""
    queue = collections.deque(items)
    here_only: collections.deque = collections.deque()  # items a worker failed on
    results: dict = {}
    lock = threading.Lock()

    def take(local_side: bool):
        with lock:
            if local_side and here_only:
                return here_only.popleft()
            return queue.popleft() if queue else None

    def serve(w: Worker) -> None:
        while (item := take(False)) is not None:
            try:
                results[item] = remote(w, item)
            except Exception as exc:  # WorkerError, TaskError, or anything else on the way: done here instead
                with lock:
                    here_only.append(item)
                if on_worker_error is not None:
                    on_worker_error(item, exc)
                if isinstance(exc, WorkerError):
                    return

    threads = [threading.Thread(target=serve, args=(w,), daemon=True) for w in pool]
    for t in threads:
        t.start()
    while True:
        while (item := take(True)) is not None:
            results[item] = local(item)
        for t in threads:
            t.join()
        if not queue and not here_only:
            return results


def cpu_seconds() -> float:
    """CPU time (s) the current workers have used since they started, by their last answers."""
    with _POOL_LOCK:
        return float(sum(w.cpu_seconds for w in _POOL))
