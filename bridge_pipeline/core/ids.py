"""Validation of bridge ids and inspection dates.

Both become Dagster dynamic partition keys and folder names, so they must be safe in
a multi-partition key (Dagster joins dimensions with ``|`` and does not check keys for
``| , [ ]``) and safe as a path component on every file system.
"""

from __future__ import annotations

import datetime as dt
import re

__all__ = [
    "BRIDGE_ID_RULE",
    "DATE_RULE",
    "InvalidIdError",
    "validate_bridge_id",
    "validate_inspection_date",
    "validate_inspection_key",
]

BRIDGE_ID_RULE = (
    "a bridge id is 1-64 ASCII characters from letters, digits, '-', '_' and '.', "
    "does not start with '.' or '_' (the landing zone ignores such folders), does not end "
    "with '.', and is not a name Windows reserves for devices (CON, PRN, AUX, NUL, "
    "COM0-COM9, LPT0-LPT9, also with an extension such as 'NUL.1')"
)
DATE_RULE = "an inspection date is a real calendar date written YYYY-MM-DD, at most one day ahead"

_BRIDGE_RE = re.compile(r"[A-Za-z0-9\-](?:[A-Za-z0-9_.\-]{0,62}[A-Za-z0-9_\-])?")
# Device names Windows reserves in every folder, with or without an extension: a bridge
# id becomes a folder name in the store and in every export a bridge owner copies around.
_WINDOWS_RESERVED = frozenset(
    {"CON", "PRN", "AUX", "NUL"} | {f"COM{i}" for i in range(10)} | {f"LPT{i}" for i in range(10)}
)
_DATE_RE = re.compile(r"\d{4}-\d{2}-\d{2}")


class InvalidIdError(ValueError):
    """A bridge id or inspection date that may not become a partition key."""


def validate_bridge_id(bridge_id: object) -> str:
    """Return ``bridge_id`` unchanged if it is allowed, else raise :class:`InvalidIdError`."""
    if not isinstance(bridge_id, str) or not _BRIDGE_RE.fullmatch(bridge_id):
        raise InvalidIdError(f"invalid bridge id {bridge_id!r}: {BRIDGE_ID_RULE}")
    stem = bridge_id.split(".", 1)[0]
    if stem.upper() in _WINDOWS_RESERVED:
        raise InvalidIdError(
            f"invalid bridge id {bridge_id!r}: {stem!r} is a device name on Windows; "
            f"{BRIDGE_ID_RULE}"
        )
    return bridge_id


def validate_inspection_date(date: object, *, today: dt.date | None = None) -> str:
    """Return ``date`` (``YYYY-MM-DD``) unchanged if it is allowed, else raise.

    ``today`` is injectable for tests; it defaults to the local calendar date. One day
    ahead is tolerated for uploads made across a time-zone boundary.
    """
    if not isinstance(date, str) or not _DATE_RE.fullmatch(date):
        raise InvalidIdError(f"invalid inspection date {date!r}: {DATE_RULE}")
    try:
        parsed = dt.date.fromisoformat(date)
    except ValueError:
        raise InvalidIdError(
            f"invalid inspection date {date!r}: not a calendar date; {DATE_RULE}"
        ) from None
    today = today or dt.date.today()
    if parsed > today + dt.timedelta(days=1):
        raise InvalidIdError(
            f"invalid inspection date {date!r}: it is in the future (today is "
            f"{today.isoformat()}); {DATE_RULE}"
        )
    return date


def validate_inspection_key(
    bridge_id: object, date: object, *, today: dt.date | None = None
) -> tuple[str, str]:
    """Validate both parts of an inspection key; return them as a tuple."""
    return validate_bridge_id(bridge_id), validate_inspection_date(date, today=today)
