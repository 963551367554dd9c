"""Robust design: H-inf mixed sensitivity, mu-synthesis (D-K iteration), PID baseline."""

from quadhinf.design.musyn import MuDesign, musyn  # noqa: F401
