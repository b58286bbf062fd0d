"""A throwaway PostgreSQL server for tests.

:func:`postgres_server` finds the server binaries (Debian's ``postgresql`` package puts
them in ``/usr/lib/postgresql/<version>/bin``, outside ``PATH``), makes a cluster in a
temporary folder with password authentication (generated passwords), starts it on a free
port on 127.0.0.1 with its socket in that folder, creates an application role and
database, yields a :class:`PostgresServer`, and always stops the server and removes the
folder. PostgreSQL refuses to run as root: as root the cluster belongs to, and the server
runs as, the ``postgres`` OS user (``runuser``); otherwise it runs as the current user.

:func:`postgres_or_skip` is what the ``postgres_server`` fixture in
``orchestration/conftest.py`` uses: when no server can be started here the tests skip and
say what to install, except when ``CI`` is set, where they fail (CI must run them;
``scripts/install-system-deps.sh --test`` installs the package).
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import re
import secrets
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "PostgresDatabase",
    "PostgresServer",
    "find_postgres_bin",
    "postgres_or_skip",
    "postgres_server",
    "unavailable_reason",
]

HOST = "127.0.0.1"
APP_ROLE = "bridge_dagster"
APP_DB = "bridge_pipeline"
# Override for a non-Debian layout (a folder holding initdb, pg_ctl, psql).
BIN_ENV = "BRIDGE_PIPELINE_PG_BIN"
_DEBIAN_GLOB = "/usr/lib/postgresql/*/bin/initdb"
_TOOLS = ("initdb", "pg_ctl", "psql", "postgres")


def find_postgres_bin() -> Path | None:
    """The folder with initdb/pg_ctl/psql: $BRIDGE_PIPELINE_PG_BIN, Debian's newest, PATH."""
    if os.environ.get(BIN_ENV):
        return Path(os.environ[BIN_ENV])

    def version(p: str) -> tuple[int, ...]:
        m = re.search(r"/postgresql/([\d.]+)/bin/", p)
        return tuple(int(x) for x in m.group(1).split(".") if x) if m else (0,)

    found = sorted(glob.glob(_DEBIAN_GLOB), key=version)
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("initdb")
    return Path(on_path).parent if on_path else None


def _is_root() -> bool:
    return os.geteuid() == 0


def unavailable_reason() -> str | None:
    """Why a server cannot be started here, or None when it can."""
    bin_dir = find_postgres_bin()
    if bin_dir is None:
        return (
            f"PostgreSQL server binaries not found ({_DEBIAN_GLOB}): install Debian's "
            "`postgresql` package (`scripts/install-system-deps.sh --test` does it as root; "
            f"elsewhere set {BIN_ENV} to the folder holding initdb)"
        )
    missing = [t for t in _TOOLS if not (bin_dir / t).is_file()]
    if missing:
        return (
            f"PostgreSQL binaries incomplete in {bin_dir}: missing {', '.join(missing)} "
            "(Debian's `postgresql` package installs them all)"
        )
    if _is_root():
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return (
                "running as root and there is no `postgres` OS user to run the server as "
                "(PostgreSQL refuses root; Debian's `postgresql` package creates the user)"
            )
        if not shutil.which("runuser"):
            return "running as root and `runuser` (util-linux) is missing"
    return None


def _ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _literal(value: str) -> str:
    return "'" + value.replace("'", "''") + "'"


def _ident(value: str) -> str:
    return '"' + value.replace('"', '""') + '"'


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def _password() -> str:
    # Characters that must be escaped in a URL, so the test exercises the quoting in
    # dagster-postgres' connection string as well as the environment variable.
    return secrets.token_urlsafe(18) + "/@:%"


@dataclass(frozen=True)
class PostgresDatabase:
    """Connection parameters of one database on the test server."""

    host: str
    port: int
    username: str
    password: str
    db_name: str

    def dagster_env(self) -> dict[str, str]:
        """The environment deploy/dagster-postgres.yaml reads."""
        return {
            "DAGSTER_PG_USERNAME": self.username,
            "DAGSTER_PG_PASSWORD": self.password,
            "DAGSTER_PG_HOST": self.host,
            "DAGSTER_PG_DB": self.db_name,
            "DAGSTER_PG_PORT": str(self.port),
        }


@dataclass
class PostgresServer:
    """A running test server; ``database`` is the application database made at start."""

    bin_dir: Path
    root: Path
    host: str
    port: int
    superuser: str
    superuser_password: str
    app_role: str
    app_password: str
    database: PostgresDatabase

    def psql(self, sql: str, *, db: str | None = None, as_app: bool = False) -> list[tuple]:
        """Run SQL with psql over TCP (password auth); return the rows as string tuples."""
        user, password = (
            (self.app_role, self.app_password)
            if as_app
            else (self.superuser, self.superuser_password)
        )
        env = {**os.environ, "PGPASSWORD": password, "PGCONNECT_TIMEOUT": "10"}
        env.pop("PGSERVICEFILE", None)
        proc = subprocess.run(
            [str(self.bin_dir / "psql"), "-X", "-q", "-A", "-t", "-F", "\x1f",
             "-v", "ON_ERROR_STOP=1", "-h", self.host, "-p", str(self.port),
             "-U", user, "-d", db or self.database.db_name, "-f", "-"],
            input=sql, env=env, capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        if proc.returncode != 0:
            raise RuntimeError(f"psql failed ({proc.returncode}): {proc.stderr.strip()}\n{sql}")
        return [tuple(line.split("\x1f")) for line in proc.stdout.splitlines() if line]

    def create_database(self, name: str) -> PostgresDatabase:
        """A new, empty database owned by the application role (one per test)."""
        self.psql(f"CREATE DATABASE {_ident(name)} OWNER {_ident(self.app_role)}", db="postgres")
        return PostgresDatabase(self.host, self.port, self.app_role, self.app_password, name)


class _Runner:
    """Runs the server's tools as the cluster's owner (``postgres`` when we are root)."""

    def __init__(self, bin_dir: Path, cwd: Path):
        self.bin_dir, self.cwd = bin_dir, cwd
        self.prefix = ["runuser", "-u", "postgres", "--"] if _is_root() else []

    def __call__(self, tool: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        env = {k: v for k, v in os.environ.items() if not k.startswith("PG")}
        env["LC_ALL"] = env["LANG"] = "C.UTF-8"
        return subprocess.run(
            [*self.prefix, str(self.bin_dir / tool), *args],
            cwd=self.cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False,
        )  # fmt: skip


def _own(path: Path) -> None:
    if _is_root():
        pw = pwd.getpwnam("postgres")
        os.chown(path, pw.pw_uid, pw.pw_gid)


def _log_tail(log: Path, n: int = 20) -> str:
    with contextlib.suppress(OSError):
        return "\n".join(log.read_text(errors="replace").splitlines()[-n:])
    return "(no server log)"


@contextlib.contextmanager
def postgres_server(*, start_timeout: float = 60) -> Iterator[PostgresServer]:
    """Start a throwaway server; yield it; always stop it and delete its files."""
    reason = unavailable_reason()
    if reason:
        raise RuntimeError(reason)
    bin_dir = find_postgres_bin()
    assert bin_dir is not None
    # /tmp rather than $TMPDIR: the postgres user must be able to reach the folder, and
    # pytest's own temp root is private to the user running it.
    root = Path(tempfile.mkdtemp(prefix="bridge-pg-", dir="/tmp" if _is_root() else None))
    data, sockets, log = root / "data", root / "sockets", root / "server.log"
    run = _Runner(bin_dir, root)
    started = False
    try:
        sockets.mkdir(mode=0o700)
        superuser_password, app_password = _password(), _password()
        pwfile = root / "pwfile"
        pwfile.write_text(superuser_password + "\n", encoding="utf-8")
        pwfile.chmod(0o600)
        for p in (root, sockets, pwfile):
            _own(p)
        r = run("initdb", "-D", str(data), "-U", "postgres", "--pwfile", str(pwfile),
                "-A", "scram-sha-256", "-E", "UTF8", "--no-locale", "--no-sync")  # fmt: skip
        pwfile.unlink()
        if r.returncode != 0:
            raise RuntimeError(f"initdb failed ({r.returncode}): {r.stderr.strip()}")

        for attempt in range(3):
            port = _free_port()
            opts = (
                f"-h {HOST} -p {port} -k {sockets} -c fsync=off -c synchronous_commit=off "
                "-c full_page_writes=off -c max_connections=200"
            )
            r = run("pg_ctl", "-D", str(data), "-l", str(log), "-w", "-t", str(int(start_timeout)),
                    "-o", opts, "start", timeout=start_timeout + 30)  # fmt: skip
            started = True  # pg_ctl may have left a postmaster even when it reports failure
            if r.returncode == 0:
                break
            tail = _log_tail(log)
            run("pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop")
            started = False
            if "could not bind" not in tail or attempt == 2:
                raise RuntimeError(f"pg_ctl start failed ({r.returncode}): {r.stderr}\n{tail}")

        server = PostgresServer(
            bin_dir=bin_dir, root=root, host=HOST, port=port, superuser="postgres",
            superuser_password=superuser_password, app_role=APP_ROLE, app_password=app_password,
            database=PostgresDatabase(HOST, port, APP_ROLE, app_password, APP_DB),
        )  # fmt: skip
        server.psql(
            f"CREATE ROLE {_ident(APP_ROLE)} LOGIN PASSWORD {_literal(app_password)}",
            db="postgres",
        )
        server.create_database(APP_DB)
        yield server
    finally:
        try:
            if started:
                r = run("pg_ctl", "-D", str(data), "-m", "fast", "-w", "-t", "60", "stop")
                if r.returncode != 0 and (data / "postmaster.pid").exists():
                    run("pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop")
                    _wait_gone(data)
        finally:
            shutil.rmtree(root, ignore_errors=True)


def _wait_gone(data: Path, timeout: float = 10) -> None:
    deadline = time.monotonic() + timeout
    while (data / "postmaster.pid").exists() and time.monotonic() < deadline:
        time.sleep(0.1)


@contextlib.contextmanager
def postgres_or_skip() -> Iterator[PostgresServer]:
    """:func:`postgres_server`, or skip (fail when ``CI`` is set) when none can start."""
    import pytest

    reason = unavailable_reason()
    if reason:
        if _ci():
            pytest.fail(f"CI is set and the PostgreSQL tests cannot run: {reason}", pytrace=False)
        pytest.skip(reason)
    with postgres_server() as server:
        yield server
