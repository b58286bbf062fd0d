"""A real ``dagster-webserver`` in a subprocess, for tests that drive the UI.

:func:`running_webserver` starts it on a free port of 127.0.0.1 with the project's
``workspace.yaml``, waits until it answers and its code location has loaded, and always
stops it (and the code server it spawned) afterwards.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

from bridge_pipeline_tests.conftest import PROJECT_ROOT

__all__ = ["WEBSERVER", "Webserver", "free_port", "running_webserver"]

WEBSERVER = Path(sys.executable).parent / "dagster-webserver"

_LOCATIONS_QUERY = """
{ workspaceOrError { __typename ... on Workspace {
    locationEntries { name loadStatus locationOrLoadError { __typename } } } } }
"""


@dataclass(frozen=True)
class Webserver:
    url: str  # http://127.0.0.1:<port>, no trailing slash
    location: str  # the code location's name (from workspace.yaml)
    log: Path  # the server's stdout and stderr


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get_json(url: str, body: dict | None = None, timeout: float = 5.0) -> dict:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=timeout) as resp:
        return json.loads(resp.read())


def _loaded_location(url: str) -> str | None:
    """The code location's name once it has loaded; None while it loads. Raises when it
    failed to load (the error is in the server's log)."""
    ws = _get_json(f"{url}/graphql", {"query": _LOCATIONS_QUERY})["data"]["workspaceOrError"]
    if ws["__typename"] != "Workspace":
        return None
    entries = ws["locationEntries"]
    if not entries or any(e["loadStatus"] != "LOADED" for e in entries):
        return None
    for e in entries:
        if e["locationOrLoadError"]["__typename"] != "RepositoryLocation":
            raise RuntimeError(f"code location {e['name']!r} failed to load")
    return entries[0]["name"]


def _stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM the server's process group (the webserver and the code server it spawned),
    SIGKILL it if it is still there after ``grace`` seconds, and reap the webserver."""
    with suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    with suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=grace)
    # whatever is left of the group (a code server slow to follow its webserver) is killed
    with suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10.0)


@contextmanager
def running_webserver(
    env: Mapping[str, str],
    log: Path,
    *,
    workspace: Path = PROJECT_ROOT / "workspace.yaml",
    timeout: float = 120.0,
) -> Iterator[Webserver]:
    """Run ``dagster-webserver -w workspace`` (cwd: the project root) with ``env`` added to
    this process's environment; yields once the UI answers and the location has loaded."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    cmd = [str(WEBSERVER), "-h", "127.0.0.1", "-p", str(port), "-w", str(workspace)]
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            cmd,
            cwd=PROJECT_ROOT,
            env={**os.environ, **env},
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group, stopped as one
        )
    try:
        deadline = time.monotonic() + timeout
        location = None
        while location is None:
            if proc.poll() is not None:
                raise RuntimeError(
                    f"dagster-webserver exited with {proc.returncode}:\n{_tail(log)}"
                )
            if time.monotonic() > deadline:
                raise TimeoutError(f"dagster-webserver not ready in {timeout:.0f} s:\n{_tail(log)}")
            try:
                _get_json(f"{url}/server_info")
                location = _loaded_location(url)
            except (urllib.error.URLError, ConnectionError, TimeoutError, ValueError):
                pass
            if location is None:
                time.sleep(0.5)
        yield Webserver(url=url, location=location, log=log)
    finally:
        _stop(proc)


def _tail(log: Path, n: int = 4000) -> str:
    return log.read_text(errors="replace")[-n:]
