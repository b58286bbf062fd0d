# Embedded default instance: SQLite files in $DAGSTER_HOME (the Makefile uses
# .dagster_home/ in the project, where it links this file). Nothing needs a server.
# For production (PostgreSQL, Kubernetes) see docs/deployment.md.

storage:
  sqlite:
    base_dir:
      env: DAGSTER_HOME

# Runs wait in a queue; at most two at once on a small machine, at most one run that
# includes a heavy reconstruction stage (sparse or dense: such runs carry the run tag
# bridge_pipeline/heavy, see orchestration/jobs.py) per instance, and at most one run per
# inspection (every run carries bridge_pipeline/inspection = <bridge>/<date>), so a
# sensor run and a backfill or re-run of the same inspection never overlap.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 2
    tag_concurrency_limits:
      - key: bridge_pipeline/heavy
        limit: 1
      - key: bridge_pipeline/inspection
        value:
          applyLimitPerUniqueValue: true
        limit: 1

run_launcher:
  module: dagster.core.launcher
  class: DefaultRunLauncher

# Ops that declare a pool share a bounded number of slots across runs.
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

# Keep sensor ticks and run history bounded on a long-lived local instance.
retention:
  sensor:
    purge_after_days:
      skipped: 7
      failure: 30
      success: -1
