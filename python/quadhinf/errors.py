"""The package's exception types. Each is a ``ValueError`` subclass, so ``except ValueError`` keeps working."""

from __future__ import annotations

__all__ = ["QuadhinfError", "SynthesisError", "ModelError"]


class QuadhinfError(ValueError):
    """Base class of the errors quadhinf raises on its own (beyond argument checks)."""


class SynthesisError(QuadhinfError):
    """A synthesis problem has no stabilising solution as posed; the message says which assumption fails."""


class ModelError(QuadhinfError):
    """A model is unusable where it was given (non-finite, improper, unstable where stability is required)."""
