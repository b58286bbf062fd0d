"""What every stage's configuration offers: a dict, a stable hash, validated copies.

A stage config is a frozen dataclass that inherits :class:`HashedConfig`; its
:attr:`~HashedConfig.hash` goes into the asset's code version and metadata, so a change
of any setting re-runs that stage and what follows it, nothing upstream.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, ClassVar, Self

__all__ = ["HashedConfig"]


class HashedConfig:
    """Mixin for frozen dataclasses: ``to_dict``, ``hash`` and ``replace``."""

    HASH_DIGITS: ClassVar[int] = 12

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    def _hash_payload(self) -> Any:
        return self.to_dict()

    @property
    def hash(self) -> str:
        """Hex digits of a SHA-256 over every setting (recorded in the artefact's metadata)."""
        blob = json.dumps(self._hash_payload(), sort_keys=True).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()[: self.HASH_DIGITS]

    def replace(self, **changes: Any) -> Self:
        """A copy with ``changes`` applied (validated again by ``__post_init__``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]
