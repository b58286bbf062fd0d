"""Soak: 200 uploads in one landing zone, 20 of them hostile (every kind the sensor must
refuse, fixtures/hostile.py), through ``flight_upload_sensor`` on a real instance.

Every good upload gets exactly one run request (deduplicated by run key, as the daemon
does), every bad one a refusal naming its file and reason, no tick hangs, nothing
outside the landing zone is opened (an audit hook watches every ``open``), and nothing
is left in /tmp. Tick times are measured by bench/bench_sensor.py, not asserted here.
"""

from __future__ import annotations

import collections
import json
import os
import sys
import tempfile
import threading
from pathlib import Path

import pytest

from bridge_pipeline_tests.factories import make_upload
from bridge_pipeline_tests.fixtures.hostile import CASES, build_case, outside_world, within
from bridge_pipeline_tests.orchestration.test_sensor import _tick as sensor_tick

pytestmark = pytest.mark.slow

N_UPLOADS, N_HOSTILE = 200, 20

_opened: list[str] = []
_recording = threading.Event()


def _audit(event: str, args: tuple) -> None:
    if _recording.is_set() and event == "open" and isinstance(args[0], (str, bytes, Path)):
        _opened.append(os.fsdecode(args[0]))


sys.addaudithook(_audit)  # audit hooks cannot be removed; it records only while asked


def _tick(instance, landing: Path, cursor: str | None):
    # a hung tick fails the test instead of hanging it
    return within(60, sensor_tick, instance, landing, cursor)


def _sensor_cases():
    kinds = [c for c in CASES if c.refused_by == "sensor"]
    return [kinds[i % len(kinds)] for i in range(N_HOSTILE)]


def test_two_hundred_uploads_twenty_hostile_through_the_sensor(instance, tmp_path, capfd):
    root = tmp_path / "soak"
    outside = outside_world(root)
    landing = root / "landing"
    hostile: dict[str, object] = {}
    for i, c in enumerate(_sensor_cases()):
        bridge, date = f"HOSTILE-{i:02d}", f"2025-{1 + i % 12:02d}-{1 + i:02d}"
        path = build_case(c, landing, outside, bridge, date)
        hostile[str(path.relative_to(landing))] = c
    good = set()
    for i in range(N_UPLOADS - N_HOSTILE):
        bridge, date = f"BR-{i // 6:03d}", f"2025-{1 + i % 6:02d}-15"
        make_upload(landing, bridge, date, n_images=2, seed=i)
        good.add(f"{bridge}/{date}")
    assert len(good) + len(hostile) == N_UPLOADS

    tmp_before = set(os.listdir(tempfile.gettempdir()))
    requests: list = []
    messages: list[str] = []
    cursor = None
    _opened.clear()
    _recording.set()
    try:
        quiet = 0
        capfd.readouterr()
        for _ in range(40):
            result = _tick(instance, landing, cursor)
            cursor = result.cursor
            requests += result.run_requests
            captured = capfd.readouterr()  # the tick's log, as the daemon's would show it
            messages += (captured.out + captured.err).splitlines()
            if result.skip_reason:
                messages.append(result.skip_reason.skip_message)
            quiet = quiet + 1 if not result.run_requests else 0
            if quiet >= 3 and not json.loads(cursor)["pending"]:
                break
    finally:
        _recording.clear()

    # Every good upload exactly one run (the daemon drops a repeated run key).
    by_key = {r.run_key: r for r in requests}
    per_upload = collections.Counter(
        f"{r.tags['bridge_pipeline/bridge']}/{r.tags['bridge_pipeline/date']}"
        for r in by_key.values()
    )
    assert set(per_upload) == good and set(per_upload.values()) == {1}
    assert len(requests) == len(by_key)  # and the sensor never asked twice
    for r in by_key.values():
        tag = r.tags["bridge_pipeline/inspection"]
        assert tag == f"{r.tags['bridge_pipeline/bridge']}/{r.tags['bridge_pipeline/date']}"

    # Every bad one refused, naming the file and the reason.
    text = "\n".join(messages)
    for rel, c in hostile.items():
        lines = [m for m in messages if "refused" in m and rel.split("/")[0] in m]
        assert lines, f"{rel} ({c.name}) was not refused"
        assert any(c.expect in m and c.names in m for m in lines), (c.name, lines)
    assert "CANARY" not in text

    # Nothing outside the landing zone was opened.
    land = os.path.realpath(landing)
    for p in _opened:
        if not os.path.isabs(p):
            assert "/" not in p and p not in ("..", "."), p  # one name under an open folder
            continue
        real = os.path.realpath(p)
        assert not real.startswith(os.path.realpath(outside)), p
        assert real not in ("/dev/zero", "/etc/passwd"), p
        if p.startswith(str(landing)):
            assert real.startswith(land + os.sep), p
    assert any(p.startswith(str(landing)) for p in _opened)  # the hook did see the scan

    # Nothing left in /tmp.
    assert set(os.listdir(tempfile.gettempdir())) - tmp_before == set()


def test_the_run_queue_runs_one_run_per_inspection_at_a_time(instance):
    from dagster import DagsterRun, DagsterRunStatus
    from dagster._utils.tags import TagConcurrencyLimitsCounter

    from bridge_pipeline.core.store import InspectionKey
    from bridge_pipeline.orchestration.partitions import inspection_tags

    limits = instance.get_concurrency_config().run_queue_config.tag_concurrency_limits

    def run(bridge: str, date: str) -> DagsterRun:
        return DagsterRun(
            job_name="inspection_job",
            status=DagsterRunStatus.STARTED,
            tags=inspection_tags(InspectionKey(bridge, date)),
        )

    counter = TagConcurrencyLimitsCounter(limits, [run("BR-1", "2026-05-01")])
    assert counter.is_blocked(run("BR-1", "2026-05-01"))
    assert not counter.is_blocked(run("BR-1", "2026-06-01"))
    assert not counter.is_blocked(run("BR-2", "2026-05-01"))
