import datetime as dt

import pytest

from bridge_pipeline.core.ids import (
    InvalidIdError,
    validate_bridge_id,
    validate_inspection_date,
    validate_inspection_key,
)

TODAY = dt.date(2026, 12, 14)


@pytest.mark.parametrize(
    "bridge",
    ["BR-0042", "a", "x" * 64, "09_NDDOT.1234", "A.b-c_d", "-lead", "CONWAY-1", "COM10", "B_"],
)
def test_valid_bridge_ids(bridge):
    assert validate_bridge_id(bridge) == bridge


@pytest.mark.parametrize(
    "bridge",
    [
        "BR|1",
        "a,b",
        "../x",
        "a/b",
        "with space",
        "",
        "x" * 65,
        ".hidden",
        "brück",
        "a[1]",
        "tab\t",
        "_hidden",
        "_",
        "BR-1.",
        "a.",
        "CON",
        "nul",
        "NUL.1",
        "Com1",
        "lpt9.txt",
        None,
        42,
    ],
)
def test_invalid_bridge_ids_say_what_is_allowed(bridge):
    with pytest.raises(InvalidIdError, match="1-64 ASCII characters"):
        validate_bridge_id(bridge)


@pytest.mark.parametrize("date", ["2026-05-01", "2024-02-29", "2026-12-15", "1999-01-01"])
def test_valid_dates(date):
    assert validate_inspection_date(date, today=TODAY) == date


@pytest.mark.parametrize(
    "date",
    [
        "2026-02-30",
        "2025-02-29",
        "2026-13-01",
        "20260501",
        "2026-5-1",
        "2026-05-01T00:00",
        "",
        " 2026-05-01",
        "2026-12-16",
        "2030-01-01",
        "２０２６-05-01",
        None,
    ],
)
def test_invalid_dates(date):
    with pytest.raises(InvalidIdError, match="YYYY-MM-DD"):
        validate_inspection_date(date, today=TODAY)


def test_future_date_message_names_today():
    with pytest.raises(InvalidIdError, match=r"in the future.*2026-12-14"):
        validate_inspection_date("2027-01-01", today=TODAY)


def test_key_validates_both():
    assert validate_inspection_key("B1", "2026-01-01", today=TODAY) == ("B1", "2026-01-01")
    with pytest.raises(InvalidIdError):
        validate_inspection_key("B|1", "2026-01-01", today=TODAY)
