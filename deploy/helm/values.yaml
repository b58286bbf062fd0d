# bridge_pipeline on Kubernetes: values for the official Dagster Helm chart.
#
#   helm repo add dagster https://dagster-io.github.io/helm
#   helm upgrade --install bridge-pipeline dagster/dagster --version 1.13.27 \
#     --namespace bridge-pipeline -f deploy/helm/values.yaml \
#     --set "dagster-user-deployments.deployments[0].image.tag=$TAG"
#
# The chart version must equal the project's dagster pin (pyproject.toml: dagster==1.13.27):
# the webserver and daemon images default to the chart version, and the user code image
# runs dagster 1.13.27; both sides read the same PostgreSQL schema.
# Before the install: the image, the PostgreSQL Secret and the data volume exist
# (docs/kubernetes.md, step by step). No credential is written in this file.

global:
  # The Secret holding the PostgreSQL password under the key `postgresql-password`,
  # created by hand or by your secret manager before the install. Every Dagster pod
  # (webserver, daemon, user code, run and step pods) reads DAGSTER_PG_PASSWORD from it.
  postgresqlSecretName: bridge-pipeline-postgresql

# The chart must not generate (and so overwrite) that Secret.
generatePostgresqlPasswordSecret: false

# Run, event-log and schedule storage: an external PostgreSQL (managed service or your own
# cluster); the chart's bundled database is for trials only.
postgresql:
  enabled: false
  postgresqlHost: postgresql.databases.svc.cluster.local
  postgresqlUsername: dagster
  postgresqlDatabase: dagster
  # SQLAlchemy 2.1 maps a bare postgresql:// URL to psycopg 3, which is not installed;
  # dagster-postgres depends on psycopg2.
  postgresqlScheme: postgresql+psycopg2
  # e.g. {sslmode: require} for a managed database
  postgresqlParams: {}
  service:
    port: 5432

####################################################################################################
# Webserver: a ClusterIP service, no ingress: inside the cluster only. From a workstation:
#   kubectl -n bridge-pipeline port-forward "$(kubectl -n bridge-pipeline get pods \
#     -l component=dagster-webserver -o name | head -1)" 3000:80
# Dagster OSS has no login: put an authenticating proxy in front before any ingress.
####################################################################################################
dagsterWebserver:
  replicaCount: 1
  service:
    type: ClusterIP
    port: 80
  resources:
    requests: {cpu: 250m, memory: 512Mi}
    limits: {memory: 1Gi}

ingress:
  enabled: false

####################################################################################################
# User code: this project's image (Dockerfile), serving bridge_pipeline.definitions over gRPC:
#   dagster api grpc -h 0.0.0.0 -p 3030 -m bridge_pipeline.definitions
####################################################################################################
dagster-user-deployments:
  enabled: true
  deployments:
    - name: bridge-pipeline
      image:
        # docker build -t <registry>/bridge-pipeline:<tag> . && docker push ...
        repository: registry.example.com/bridge-pipeline
        # One tag per build (a git sha), never "latest": every run and step pod of a run
        # then uses exactly the code that the run was launched from. Set it on the
        # command line (--set ...image.tag=$TAG); this one is a placeholder.
        tag: "0.1.0"
        pullPolicy: IfNotPresent
      dagsterApiGrpcArgs:
        - "-m"
        - "bridge_pipeline.definitions"
      port: 3030
      # Run pods (K8sRunLauncher) and step pods (k8s_job_executor) get this deployment's
      # image, environment, volumes and service account.
      includeConfigInLaunchedRuns:
        enabled: true
      env:
        # Each step of a run is its own Kubernetes Job, sized by the stage's op tags
        # (bridge_pipeline/orchestration/k8s.py).
        - name: BRIDGE_PIPELINE_EXECUTOR
          value: k8s
        - name: BRIDGE_PIPELINE_LANDING
          value: /data/landing
        - name: BRIDGE_PIPELINE_STORE
          value: /data/store
        # Dense reconstruction asks for one nvidia.com/gpu on nodes with this label.
        # On a cluster without GPU nodes set BRIDGE_PIPELINE_K8S_DENSE_GPU to "0", or its
        # steps wait unscheduled. GKE: cloud.google.com/gke-accelerator=<type>.
        - name: BRIDGE_PIPELINE_K8S_DENSE_GPU
          value: "1"
        - name: BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR
          value: nvidia.com/gpu.present=true
      # The landing zone and the artefact store: one ReadWriteMany claim (NFS, CephFS,
      # EFS, Azure Files, Filestore) shared by the code server (the upload sensor reads
      # the landing zone) and every run and step pod, mounted at /data.
      volumes:
        - name: bridge-data
          persistentVolumeClaim:
            claimName: bridge-pipeline-data
      volumeMounts:
        - name: bridge-data
          mountPath: /data
      # The code server imports the whole stack (dagster, pycolmap, open3d, ...: about
      # 0.5 GB resident). Run pods inherit these figures; they only orchestrate, since
      # every step runs in its own pod with the stage's own requests.
      resources:
        requests: {cpu: 250m, memory: 1Gi}
        limits: {memory: 2Gi}

####################################################################################################
# Runs: one Kubernetes Job per run (K8sRunLauncher); its steps are further Jobs.
####################################################################################################
runLauncher:
  type: K8sRunLauncher
  config:
    k8sRunLauncher:
      # Launched Jobs go to the release namespace; the image, environment and the /data
      # volume come from the user deployment (includeConfigInLaunchedRuns above).
      # dagster-k8s deletes finished Jobs after a day (ttl_seconds_after_finished).
      jobNamespace: ~
      loadInclusterConfig: true

####################################################################################################
# Daemon: sensors (flight uploads, stale stages), the run queue, run monitoring.
####################################################################################################
dagsterDaemon:
  enabled: true
  resources:
    requests: {cpu: 250m, memory: 512Mi}
    limits: {memory: 1Gi}
  # Local equivalent: the run_coordinator of the project's dagster.yaml.
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator
    config:
      queuedRunCoordinator:
        # Each run is a small orchestrating pod; the steps' requests decide how many fit.
        # Raise with the cluster (dagster.yaml allows 2 on one small machine).
        maxConcurrentRuns: 8
        # As in dagster.yaml: at most one run tagged bridge_pipeline/heavy in the
        # instance at a time (sparse and dense reconstruction use every core they get
        # and several GB). The limit counts runs that carry the tag (set at launch or by
        # a sensor); asset tags alone do not put it on a run.
        tagConcurrencyLimits:
          - key: bridge_pipeline/heavy
            limit: 1
          # one run per inspection at a time (every run carries this tag)
          - key: bridge_pipeline/inspection
            value:
              applyLimitPerUniqueValue: true
            limit: 1
  runMonitoring:
    enabled: true
    # Pulling the ~2.5 GB image onto a fresh (autoscaled, GPU) node takes minutes.
    startTimeoutSeconds: 900

# The chart's own `concurrency` block (pools/runs) must stay off: Dagster refuses
# `concurrency: pools/runs` next to the run coordinator's limits above. The op pool limit
# goes in as the plain instance setting instead (additionalInstanceConfig below).
concurrency:
  enabled: false

additionalInstanceConfig:
  # Ops that declare a pool share slots across runs: dense_reconstruction uses pool "gpu".
  # Every pool without its own limit gets this many; set it to the GPUs you give dense
  # reconstruction, or per pool: dagster instance concurrency set gpu <n>.
  concurrency:
    default_op_concurrency_limit: 2

telemetry:
  enabled: false

# As in dagster.yaml: keep sensor ticks bounded on a long-lived instance.
retention:
  enabled: true
  sensor:
    purgeAfterDays:
      skipped: 7
      failure: 30
      success: -1
