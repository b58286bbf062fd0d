# bridge_pipeline: the Dagster webserver and daemon with this code and its system libraries.
#   docker build -t bridge-pipeline .
#   mkdir -p data/landing data/store && sudo chown -R 10001:10001 data   # writable for uid 10001
#   docker run -e BRIDGE_PIPELINE_UI_HOST=0.0.0.0 -p 127.0.0.1:3000:3000 \
#              -v $PWD/data:/data bridge-pipeline                           # webserver
#   docker run -v $PWD/data:/data bridge-pipeline dagster-daemon run      # daemon
# Everything runs as the unprivileged user `bridge` (uid and gid 10001), not as root.
# Production storage (PostgreSQL): docs/deployment.md.
# Kubernetes (Dagster Helm chart, deploy/helm/values.yaml; docs/kubernetes.md): the same
# image is the user-code server, whose command the chart sets (replacing CMD):
#   dagster api grpc -h 0.0.0.0 -p 3030 -m bridge_pipeline.definitions
# and every run and step pod (`dagster api execute_run` / `execute_step`) it launches.
FROM python:3.11-slim-bookworm

# libusb-1.0-0: needed by `import open3d`; libgl1/libglib2.0-0/libgomp1: open3d and
# pycolmap's native parts.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libglib2.0-0 libgl1 \
 && rm -rf /var/lib/apt/lists/*

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    DAGSTER_HOME=/opt/dagster/home \
    BRIDGE_PIPELINE_LANDING=/data/landing \
    BRIDGE_PIPELINE_STORE=/data/store

WORKDIR /opt/bridge_pipeline
COPY pyproject.toml README.md ./
COPY bridge_pipeline ./bridge_pipeline
# The build fails here, not on the cluster, if a native library or the k8s executor is
# missing: the code location loads as the user-code server will load it.
RUN pip install --no-cache-dir . \
 && python -c "import open3d, pycolmap, cv2, ifcopenshell, bridge_pipeline.definitions" \
 && BRIDGE_PIPELINE_EXECUTOR=k8s python -c "import dagster_postgres; \
from bridge_pipeline.definitions import defs; \
assert defs.resolve_job_def('inspection_job').executor_def.name == 'k8s'"

COPY dagster.yaml workspace.yaml ./
# The code and the installed packages stay root's (read-only to the processes); the
# instance and the data folders belong to `bridge`. A named volume mounted at one of
# these paths starts with this ownership; a host folder needs it (chown above).
RUN groupadd --system --gid 10001 bridge \
 && useradd --system --uid 10001 --gid bridge --no-log-init --create-home bridge \
 && mkdir -p "$DAGSTER_HOME" /data/landing /data/store \
 && cp dagster.yaml "$DAGSTER_HOME/dagster.yaml" \
 && chown -R bridge:bridge "$DAGSTER_HOME" /data

# 3000: webserver (docker run); 3030: user-code gRPC server (Kubernetes)
EXPOSE 3000 3030
# The webserver binds to $BRIDGE_PIPELINE_UI_HOST, 127.0.0.1 unless set: to reach it from
# the host, set it to 0.0.0.0 and publish on loopback only (docs/operations.md):
#   docker run -e BRIDGE_PIPELINE_UI_HOST=0.0.0.0 -p 127.0.0.1:3000:3000 ...
ENV BRIDGE_PIPELINE_UI_HOST=127.0.0.1
# Numeric, so that Kubernetes' runAsNonRoot can check it without reading /etc/passwd.
USER 10001:10001
CMD ["sh", "-c", "exec dagster-webserver -h \"$BRIDGE_PIPELINE_UI_HOST\" -p 3000 -w workspace.yaml"]
