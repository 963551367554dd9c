"""Where the tests find the shared third-party flight logs (``../shared/flightlogs`` beside the repository, as
its README says; never copied into it) and the skip mark for a log that is absent."""

import pathlib

import pytest

LOGS = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "flightlogs"
if not LOGS.is_dir():  # a worktree or clone elsewhere on this machine
    LOGS = pathlib.Path("/work/shared/flightlogs")
ULG = LOGS / "px4_testflight1.ulg"
BIN = LOGS / "ardupilot_erle_brain3.BIN"
BFL = LOGS / "betaflight_4.2.0_LOG00037.BFL"
BENCH = LOGS / "betaflight_4.2.11_bench_2logs.bbl"


def need(path: pathlib.Path):
    """Skip mark for a test that needs the shared log ``path``."""
    return pytest.mark.skipif(not path.is_file(), reason=f"shared log {path.name} absent")
