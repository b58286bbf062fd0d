"""Kubernetes resources per stage: the ``dagster-k8s/config`` op tag of each stage asset.

With ``BRIDGE_PIPELINE_EXECUTOR=k8s`` every step of a run is its own Kubernetes Job
(``dagster_k8s.k8s_job_executor``); this module says what each step's pod asks for. Other
executors ignore the tag. Deployment: docs/kubernetes.md.

Figures: each stage of the sample's second inspection (SAMPLE-001 2026-09-15, 30 photos of
1600 x 1200 px) materialized on its own on 2 shared cores, peak resident memory of the
whole process tree (workers included) sampled every 0.1 s; dense from its bench
(docs/dense.md, same measure):

=====================  ==========  ==============  ===================================
stage                  peak RSS    CPU seconds     why the tier
=====================  ==========  ==============  ===================================
flight_images          0.5 GB      1               light (the imports are most of it)
sparse_reconstruction  1.6 GB      275             heavy: COLMAP threads on every core
dense_reconstruction   1.7-2.4 GB  3.3-4.6 per     heavy: 4.05 GB on fountain-P11;
                       (30-50 im.) image           budget 8 GB for 50 images
defect_masks           0.9 GB      8 (2 workers)   heavy: up to 4 worker processes, and
                                                   drone photos are 12-20 MP, not 1.9
mapped_defects         1.2 GB      8 (2 workers)   heavy: up to 4 workers, each sent the
                                                   cloud (1 M points here)
georeferenced_cloud    0.7 GB      11              medium: open3d on the fused cloud
growth_diffs           1.0 GB      60 (one core)   medium
element_labels         -           -               medium (cloud segmentation)
damage_cubes, exports  0.5-0.6 GB  under 2         light
=====================  ==========  ==============  ===================================

Requests are what the scheduler reserves (measured peak with room for full-size photos
and longer flights); memory limits are where the kernel kills the step, so they sit above
the stage's budget; CPU limits are twice the request so a step can use an idle node. The
worker-pool stages size their pools from ``os.cpu_count()``, which in a pod is the
node's core count, capped at 4: a request of 4 cores matches it.

Dense reconstruction also asks for one NVIDIA GPU (COLMAP PatchMatch runs on CUDA when
the image's pycolmap has it) and is placed on GPU nodes by a node selector and a
toleration. The project's Dockerfile installs the CPU pycolmap wheel: on that image the
stage runs its CPU path on the GPU node, hence the CPU and memory figures above stay.
Set ``BRIDGE_PIPELINE_K8S_DENSE_GPU=0`` on a cluster without GPU nodes (the step would
otherwise wait unscheduled), and ``BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR`` to
``key=value[,key=value]`` for your GPU nodes' labels (empty: no node selector). Both are
read when the code location loads, so set them on the user-code deployment (the chart
passes its environment on to run and step pods).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "DENSE_GPU_ENV",
    "GPU_NODE_SELECTOR_ENV",
    "GPU_RESOURCE",
    "K8S_CONFIG_TAG",
    "STAGE_RESOURCES",
    "StageResources",
    "stage_op_tags",
]

K8S_CONFIG_TAG = "dagster-k8s/config"
GPU_RESOURCE = "nvidia.com/gpu"
DENSE_GPU_ENV = "BRIDGE_PIPELINE_K8S_DENSE_GPU"
GPU_NODE_SELECTOR_ENV = "BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR"

# The label NVIDIA's GPU feature discovery (GPU operator) puts on GPU nodes; GKE uses
# cloud.google.com/gke-accelerator=<type>, EKS/AKS node groups often a label of your own.
DEFAULT_GPU_NODE_SELECTOR = {"nvidia.com/gpu.present": "true"}
# GPU node pools are usually tainted so that only pods that ask for a GPU land there.
GPU_TOLERATIONS = ({"key": GPU_RESOURCE, "operator": "Exists", "effect": "NoSchedule"},)


@dataclass(frozen=True)
class StageResources:
    """What one stage's pod asks for, in Kubernetes quantities (``"4"``, ``"500m"``,
    ``"6Gi"``). ``gpu`` adds one ``nvidia.com/gpu`` and the GPU node placement."""

    cpu_request: str
    memory_request: str
    cpu_limit: str
    memory_limit: str
    gpu: bool = False


_LIGHT = StageResources(cpu_request="500m", memory_request="1Gi", cpu_limit="1", memory_limit="2Gi")
_MEDIUM = StageResources(cpu_request="2", memory_request="2Gi", cpu_limit="4", memory_limit="4Gi")

STAGE_RESOURCES: Mapping[str, StageResources] = {
    "flight_images": _LIGHT,
    "sparse_reconstruction": StageResources(
        cpu_request="4", memory_request="4Gi", cpu_limit="8", memory_limit="8Gi"
    ),
    "dense_reconstruction": StageResources(
        cpu_request="4", memory_request="6Gi", cpu_limit="8", memory_limit="10Gi", gpu=True
    ),
    "georeferenced_cloud": _MEDIUM,
    "element_labels": _MEDIUM,
    "defect_masks": StageResources(
        cpu_request="4", memory_request="4Gi", cpu_limit="8", memory_limit="8Gi"
    ),
    "growth_diffs": _MEDIUM,
    "mapped_defects": StageResources(
        cpu_request="4", memory_request="4Gi", cpu_limit="8", memory_limit="8Gi"
    ),
    "damage_cubes": _LIGHT,
    "ifc_export": _LIGHT,
    "revit_csv": _LIGHT,
    "gis_layers": _LIGHT,
    "inspection_report": _LIGHT,
}


def _env_flag(name: str, default: bool) -> bool:
    raw = os.environ.get(name, "").strip().lower()
    if not raw:
        return default
    if raw in ("1", "true", "yes", "on"):
        return True
    if raw in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{name} must be 1/0 (true/false), got {raw!r}")


def _env_node_selector(name: str) -> dict[str, str]:
    if name not in os.environ:
        return dict(DEFAULT_GPU_NODE_SELECTOR)
    selector: dict[str, str] = {}
    for item in filter(None, (p.strip() for p in os.environ[name].split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{name} must be key=value[,key=value], got {os.environ[name]!r}")
        selector[key.strip()] = value.strip()
    return selector


def stage_op_tags(
    stage: str,
    *,
    gpu: bool | None = None,
    gpu_node_selector: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The op tags that size ``stage``'s pod under the k8s job executor.

    Parameters
    ----------
    stage : str
        The stage asset's name (a key of :data:`STAGE_RESOURCES`).
    gpu : bool, optional
        Whether a GPU stage asks for its GPU; default ``$BRIDGE_PIPELINE_K8S_DENSE_GPU``
        (on unless ``0``). Stages without a GPU ignore it.
    gpu_node_selector : mapping, optional
        Node labels for GPU stages; default ``$BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR``,
        else ``nvidia.com/gpu.present=true``. Empty: no node selector.

    Returns
    -------
    dict
        ``{"dagster-k8s/config": {"container_config": {"resources": ...}, ...}}``.
    """
    if stage not in STAGE_RESOURCES:
        raise ValueError(
            f"no Kubernetes resources for stage {stage!r}; known: {sorted(STAGE_RESOURCES)}"
        )
    spec = STAGE_RESOURCES[stage]
    requests: dict[str, str] = {"cpu": spec.cpu_request, "memory": spec.memory_request}
    limits: dict[str, str] = {"cpu": spec.cpu_limit, "memory": spec.memory_limit}
    config: dict[str, Any] = {
        "container_config": {"resources": {"requests": requests, "limits": limits}}
    }
    if spec.gpu and (gpu if gpu is not None else _env_flag(DENSE_GPU_ENV, True)):
        # Extended resources: the limit is what counts; a request, if given, must equal it.
        requests[GPU_RESOURCE] = limits[GPU_RESOURCE] = "1"
        selector = (
            dict(gpu_node_selector)
            if gpu_node_selector is not None
            else _env_node_selector(GPU_NODE_SELECTOR_ENV)
        )
        pod_spec: dict[str, Any] = {"tolerations": [dict(t) for t in GPU_TOLERATIONS]}
        if selector:
            pod_spec["node_selector"] = selector
        config["pod_spec_config"] = pod_spec
    return {K8S_CONFIG_TAG: config}
