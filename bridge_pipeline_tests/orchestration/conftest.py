import shutil

import pytest
from dagster import DagsterInstance

from bridge_pipeline_tests.conftest import PROJECT_ROOT


@pytest.fixture
def dagster_home(tmp_path_factory, monkeypatch):
    """A temporary DAGSTER_HOME holding the project's own dagster.yaml."""
    home = tmp_path_factory.mktemp("dagster_home")
    shutil.copy(PROJECT_ROOT / "dagster.yaml", home / "dagster.yaml")
    monkeypatch.setenv("DAGSTER_HOME", str(home))
    return home


@pytest.fixture
def instance(dagster_home) -> DagsterInstance:
    """A real instance (SQLite, the project's configuration) in a temporary home."""
    inst = DagsterInstance.get()
    try:
        yield inst
    finally:
        inst.dispose()


@pytest.fixture(scope="session")
def postgres_server():
    """A throwaway PostgreSQL server for the session (bridge_pipeline_tests/postgres.py).

    Skips, naming the Debian package to install, when no server binaries are found; fails
    instead when ``CI`` is set.
    """
    from bridge_pipeline_tests.postgres import postgres_or_skip

    with postgres_or_skip() as server:
        yield server
