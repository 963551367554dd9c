"""The base of quadhinf's result records: frozen dataclasses that also read like the dicts the API names.

``m.overshoot`` and ``m["overshoot"]`` both work, ``dict(m)`` gives the plain mapping, and the repr is one line
with the numbers rounded, so results print well in a notebook or a log.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

__all__ = ["Record"]


class Record(Mapping):
    """Mixin for a ``@dataclass(frozen=True)`` result: read-only mapping access over its fields."""

    def __getitem__(self, key: str) -> Any:
        if isinstance(key, str) and key in self._field_names():
            return getattr(self, key)
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._field_names())

    def __len__(self) -> int:
        return len(self._field_names())

    @classmethod
    def _field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def __repr__(self) -> str:
        def fmt(v):
            if isinstance(v, float | np.floating):
                return f"{float(v):.4g}"
            if isinstance(v, np.ndarray):
                return f"array(shape={v.shape})"
            return repr(v)

        body = ", ".join(f"{k}={fmt(getattr(self, k))}" for k in self._field_names())
        return f"{type(self).__name__}({body})"
