"""How a record's payload becomes the bytes of its MCAP message: compact JSON, read back exactly.

The recorder's writer thread encodes every JSON record with
:func:`encode_payload`; the readers decode what it wrote
(``logs/columns.py``, ``logs/reader.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import msgspec


def _numpy_to_builtin(value: Any) -> Any:
    """msgspec's hook for what it cannot encode itself: numpy scalars and arrays become Python values."""
    tolist = getattr(value, "tolist", None)
    if tolist is None:
        raise TypeError(f"cannot encode {type(value).__name__} as JSON")
    return tolist()


_ENCODER = msgspec.json.Encoder(enc_hook=_numpy_to_builtin)


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """Compact JSON of ``payload`` (msgspec: ~1 µs, a quarter of the stdlib's time).

    NaN and infinities become ``null``, numpy values plain numbers; floats
    are written in their shortest round-trip form, so they read back exactly.
    Raises ``TypeError`` when a value cannot be JSON at all.
    """
    return _ENCODER.encode(payload)
