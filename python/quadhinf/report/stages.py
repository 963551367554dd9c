"""Stage bookkeeping for the reproduce pipeline: timing, progress lines, and honest skips.

A stage whose input was not produced is ``skipped``; a stage that raised is ``failed`` with its one-line reason
(never replaced by a stand-in result). The report shows both, so a reader always knows which numbers were actually
computed.
"""

from __future__ import annotations

import os
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class StageRecord:
    """What happened in one stage: ``status`` is ok, skipped or failed; ``seconds`` of wall time."""

    key: str
    axis: str | None
    track: str | None
    status: str
    seconds: float
    note: str = ""
    detail: str = ""
    cpu_seconds: float = 0.0
    #: Id of the process that ran the stage (the parts of the pipeline may run in worker processes).
    pid: int = field(default_factory=os.getpid)

    def as_dict(self) -> dict:
        return {
            "key": self.key, "axis": self.axis, "track": self.track, "status": self.status,
            "seconds": round(self.seconds, 4), "cpu_seconds": round(self.cpu_seconds, 4), "note": self.note,
        }


@dataclass
class StageRunner:
    """Runs stages, times them, prints progress lines to ``stream`` (stderr by default)."""

    verbose: bool = True
    stream: Any = None
    records: list[StageRecord] = field(default_factory=list)
    t_start: float = field(default_factory=time.perf_counter)
    cpu_start: float = field(default_factory=time.process_time)

    def log(self, message: str) -> None:
        if self.verbose:
            elapsed = time.perf_counter() - self.t_start
            print(f"[{elapsed:6.1f} s] {message}", file=self.stream or sys.stderr, flush=True)

    def run(
        self,
        key: str,
        fn: Callable[[], Any],
        *,
        axis: str | None = None,
        track: str | None = None,
        requires: dict[str, Any] | None = None,
    ) -> Any:
        """Run ``fn()`` as stage ``key``; return its value, or None when it was not run or failed.

        ``requires`` maps the names of the inputs the stage needs to their values: any None skips the stage.
        """
        label = " ".join(x for x in (axis, track, key) if x)
        missing = [name for name, value in (requires or {}).items() if value is None]
        if missing:
            rec = StageRecord(key, axis, track, "skipped", 0.0, f"needs {', '.join(missing)}, which was not produced")
            self.records.append(rec)
            self.log(f"{label:<40} skipped ({rec.note})")
            return None
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            value = fn()
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # a failing stage must not hide the stages that do work; it is reported
            msg = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
            rec = StageRecord(key, axis, track, "failed", time.perf_counter() - t0, msg, traceback.format_exc())
            self.records.append(rec)
            self.log(f"{label:<40} FAILED after {rec.seconds:.2f} s: {msg}")
            return None
        rec = StageRecord(key, axis, track, "ok", time.perf_counter() - t0, cpu_seconds=time.process_time() - c0)
        self.records.append(rec)
        self.log(f"{label:<40} ok ({rec.seconds:.2f} s, cpu {rec.cpu_seconds:.2f} s)")
        return value

    def total_seconds(self) -> float:
        return time.perf_counter() - self.t_start

    def total_cpu_seconds(self) -> float:
        """CPU time of this process (all threads, s) since the runner started."""
        return time.process_time() - self.cpu_start

    def failed(self) -> list[StageRecord]:
        return [r for r in self.records if r.status == "failed"]
