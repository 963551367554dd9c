"""Analysis: H-inf norms, step metrics, structured singular values (mu)."""

from quadhinf.analysis.mu import mu  # noqa: F401
