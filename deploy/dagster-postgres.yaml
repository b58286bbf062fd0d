# Production instance: run, event-log and schedule storage in PostgreSQL, so the
# webserver, the daemon and every run process (on one host or several) share one
# instance. Install it as $DAGSTER_HOME/dagster.yaml:
#   cp deploy/dagster-postgres.yaml "$DAGSTER_HOME/dagster.yaml"
# See docs/deployment.md ("Production instance (PostgreSQL)") for the database, the
# role, backups, and the environment below. Keep the queue, concurrency, telemetry and
# retention sections in step with the project's dagster.yaml (the local SQLite instance);
# bridge_pipeline_tests/orchestration/test_postgres.py checks that they agree.

# Every connection setting comes from the environment; no credential is ever written
# here. All five variables must be set where Dagster runs (webserver, daemon, run
# workers): a missing one stops the instance from loading with an error that names it.
storage:
  postgres:
    postgres_db:
      username:
        env: DAGSTER_PG_USERNAME
      password:
        env: DAGSTER_PG_PASSWORD
      hostname:
        env: DAGSTER_PG_HOST
      db_name:
        env: DAGSTER_PG_DB
      port:
        env: DAGSTER_PG_PORT
      # SQLAlchemy 2.1 maps a bare `postgresql://` URL to the psycopg (3) driver, which
      # is not installed: dagster-postgres depends on psycopg2-binary. Name the driver.
      scheme: postgresql+psycopg2

# Runs wait in a queue that the daemon drains (`dagster-daemon run`; `dagster dev`
# starts one). At most four runs at once; at most one run tagged bridge_pipeline/heavy
# (sparse and dense reconstruction use every core and much memory), and at most one run
# tagged bridge_pipeline/gpu (stages that need the accelerator; one card per host), and
# at most one run per inspection (bridge_pipeline/inspection = <bridge>/<date>).
# Other runs pass the heavy/GPU ones in the queue while those wait.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 4
    tag_concurrency_limits:
      - key: bridge_pipeline/heavy
        limit: 1
      - key: bridge_pipeline/gpu
        limit: 1
      - key: bridge_pipeline/inspection
        value:
          applyLimitPerUniqueValue: true
        limit: 1

run_launcher:
  module: dagster.core.launcher
  class: DefaultRunLauncher

# Ops that declare a pool share a bounded number of slots across runs; a pool nobody
# configured (`dagster instance concurrency set <pool> <n>`) gets this many. Slots live
# in PostgreSQL, so the limit holds across every process on the instance.
# (This is the form that combines with the run_coordinator limits above: Dagster refuses
# `concurrency: pools:` / `runs:` next to max_concurrent_runs in run_coordinator.)
concurrency:
  default_op_concurrency_limit: 2

# Runs whose worker died: a run stuck STARTING is failed after start_timeout_seconds,
# and one running past its `dagster/max_runtime` tag (inspection_job: 24 h) is failed.
# Runs executed by the `bridge-pipeline` command carry their host and pid and are
# marked failed by the next command once that process is gone (docs/operations.md).
run_monitoring:
  enabled: true
  start_timeout_seconds: 600
  max_resume_run_attempts: 0
  poll_interval_seconds: 120

telemetry:
  enabled: false

# Same as dagster.yaml: keep sensor ticks bounded; runs and their events are kept.
retention:
  sensor:
    purge_after_days:
      skipped: 7
      failure: 30
      success: -1
