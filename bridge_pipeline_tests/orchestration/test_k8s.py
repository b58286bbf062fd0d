"""The Kubernetes deployment without a cluster: the executor choice, the pods each stage
asks for, the executor's run config, and the Helm values."""

from __future__ import annotations

import re
import tomllib

import pytest
import yaml
from dagster import DagsterInvalidConfigError, validate_run_config
from dagster_k8s import k8s_job_executor
from dagster_k8s.job import (
    DagsterK8sJobConfig,
    construct_dagster_k8s_job,
    get_user_defined_k8s_config,
)

from bridge_pipeline.definitions import EXECUTOR_ENV, build_definitions, select_executor
from bridge_pipeline.orchestration.assets import ALL_ASSETS
from bridge_pipeline.orchestration.k8s import (
    GPU_RESOURCE,
    K8S_CONFIG_TAG,
    STAGE_RESOURCES,
    stage_op_tags,
)
from bridge_pipeline.orchestration.resources import LandingZone, StoreResource
from bridge_pipeline_tests.conftest import PROJECT_ROOT

HEAVY = ("sparse_reconstruction", "dense_reconstruction", "mapped_defects", "defect_masks")
LIGHT = ("flight_images", "damage_cubes", "ifc_export", "revit_csv", "gis_layers")
VALUES = PROJECT_ROOT / "deploy" / "helm" / "values.yaml"
GB = 1e9


def _quantity(q: str) -> float:
    """A Kubernetes quantity as a number (cores or bytes): ``500m`` -> 0.5, ``6Gi``."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)(m|Ki|Mi|Gi|Ti|k|M|G|T)?", q)
    assert m, f"not a Kubernetes quantity: {q!r}"
    scale = {None: 1, "m": 1e-3, "k": 1e3, "M": 1e6, "G": 1e9, "T": 1e12}
    scale |= {"Ki": 2**10, "Mi": 2**20, "Gi": 2**30, "Ti": 2**40}
    return float(m.group(1)) * scale[m.group(2)]


@pytest.fixture
def k8s_defs(monkeypatch, tmp_path):
    monkeypatch.setenv(EXECUTOR_ENV, "k8s")
    return build_definitions(
        {
            "landing": LandingZone(root=str(tmp_path / "landing")),
            "store": StoreResource(root=str(tmp_path / "store")),
        }
    )


def _step_k8s_config(job, stage: str):
    """What dagster-k8s reads from the step's tags (validated against its schema)."""
    return get_user_defined_k8s_config(job.graph.node_named(stage).tags)


def test_the_env_var_selects_the_k8s_job_executor_for_every_job(k8s_defs):
    job = k8s_defs.resolve_job_def("inspection_job")
    assert job.executor_def is k8s_job_executor
    # the implicit job behind the stale-stage sensor and ad-hoc materializations too
    assert k8s_defs.resolve_implicit_global_asset_job_def().executor_def is k8s_job_executor


def test_without_the_env_var_the_default_executor_stays(monkeypatch):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    job = build_definitions().resolve_job_def("inspection_job")
    assert job.executor_def is not k8s_job_executor
    assert job.executor_def.name == "multi_or_in_process_executor"
    # the argument wins over the environment, both ways
    monkeypatch.setenv(EXECUTOR_ENV, "k8s")
    assert (
        build_definitions(executor="default").resolve_job_def("inspection_job").executor_def.name
        == "multi_or_in_process_executor"
    )
    monkeypatch.delenv(EXECUTOR_ENV)
    assert (
        build_definitions(executor="k8s").resolve_job_def("inspection_job").executor_def
        is k8s_job_executor
    )


def test_an_unknown_executor_is_refused_by_name():
    with pytest.raises(ValueError, match="celery"):
        select_executor("celery")


def test_every_stage_asset_has_a_pod_size():
    stages = {key.to_user_string() for a in ALL_ASSETS for key in a.keys}
    assert stages == set(STAGE_RESOURCES)
    with pytest.raises(ValueError, match="no_such_stage"):
        stage_op_tags("no_such_stage")


@pytest.mark.parametrize("stage", HEAVY)
def test_heavy_stages_request_several_cores_and_gigabytes(k8s_defs, stage):
    job = k8s_defs.resolve_job_def("inspection_job")
    res = _step_k8s_config(job, stage).container_config["resources"]
    assert _quantity(res["requests"]["cpu"]) >= 4
    assert _quantity(res["requests"]["memory"]) >= 4 * GB
    for kind in ("cpu", "memory"):
        assert _quantity(res["limits"][kind]) >= _quantity(res["requests"][kind])
    light = _step_k8s_config(job, "flight_images").container_config["resources"]
    assert _quantity(res["requests"]["memory"]) > _quantity(light["requests"]["memory"])


@pytest.mark.parametrize("stage", LIGHT)
def test_light_stages_stay_small(k8s_defs, stage):
    res = _step_k8s_config(k8s_defs.resolve_job_def("inspection_job"), stage).container_config[
        "resources"
    ]
    assert _quantity(res["requests"]["cpu"]) <= 1
    assert _quantity(res["requests"]["memory"]) <= 1 * 2**30
    assert GPU_RESOURCE not in res["limits"]


def test_dense_asks_for_a_gpu_node_and_room_for_its_memory_budget(k8s_defs):
    job = k8s_defs.resolve_job_def("inspection_job")
    cfg = _step_k8s_config(job, "dense_reconstruction")
    res = cfg.container_config["resources"]
    assert res["limits"][GPU_RESOURCE] == "1" == res["requests"][GPU_RESOURCE]
    # the CPU path (the shipped image's pycolmap has no CUDA) may use 8 GB on 50 images
    assert _quantity(res["limits"]["memory"]) >= 8 * GB
    assert cfg.pod_spec_config["node_selector"]
    assert {"key": GPU_RESOURCE, "operator": "Exists", "effect": "NoSchedule"} in (
        cfg.pod_spec_config["tolerations"]
    )
    assert job.graph.node_named("dense_reconstruction").definition.pool == "gpu"
    # only dense asks for a GPU (element_labels is outside inspection_job: all assets)
    every_asset = k8s_defs.resolve_implicit_global_asset_job_def()
    for stage in sorted(set(STAGE_RESOURCES) - {"dense_reconstruction"}):
        step = _step_k8s_config(every_asset, stage)
        assert GPU_RESOURCE not in step.container_config["resources"]["limits"], stage
        assert not step.pod_spec_config, stage
    # the existing asset tag stays
    spec = next(
        s for s in k8s_defs.resolve_all_asset_specs() if s.key.path == ["dense_reconstruction"]
    )
    assert spec.tags.get("bridge_pipeline/heavy") == "cpu"


def test_the_step_tags_make_a_valid_kubernetes_job(k8s_defs):
    """dagster-k8s turns the tags into the step's V1Job as it would on a cluster."""
    job = k8s_defs.resolve_job_def("inspection_job")
    k8s_job = construct_dagster_k8s_job(
        DagsterK8sJobConfig(
            job_image="registry.example.com/bridge-pipeline:test",
            dagster_home="/opt/dagster/dagster_home",
            instance_config_map="bridge-pipeline-dagster-instance",
        ),
        ["dagster", "api", "execute_step"],
        "dagster-step-test",
        user_defined_k8s_config=_step_k8s_config(job, "dense_reconstruction"),
        pod_name="dagster-step-test",
        component="step_worker",
    )
    pod = k8s_job.spec.template.spec
    assert pod.containers[0].resources.limits[GPU_RESOURCE] == "1"
    assert pod.containers[0].resources.requests["cpu"] == "4"
    assert pod.node_selector == {"nvidia.com/gpu.present": "true"}
    assert pod.tolerations[0].key == GPU_RESOURCE


def test_the_gpu_request_can_be_switched_off_for_a_cpu_only_cluster(monkeypatch):
    cfg = stage_op_tags("dense_reconstruction", gpu=False)[K8S_CONFIG_TAG]
    assert GPU_RESOURCE not in cfg["container_config"]["resources"]["limits"]
    assert "pod_spec_config" not in cfg
    monkeypatch.setenv("BRIDGE_PIPELINE_K8S_DENSE_GPU", "0")
    assert "pod_spec_config" not in stage_op_tags("dense_reconstruction")[K8S_CONFIG_TAG]
    monkeypatch.setenv("BRIDGE_PIPELINE_K8S_DENSE_GPU", "1")
    monkeypatch.setenv(
        "BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR", "cloud.google.com/gke-accelerator=nvidia-l4"
    )
    pod = stage_op_tags("dense_reconstruction")[K8S_CONFIG_TAG]["pod_spec_config"]
    assert pod["node_selector"] == {"cloud.google.com/gke-accelerator": "nvidia-l4"}
    monkeypatch.setenv("BRIDGE_PIPELINE_K8S_GPU_NODE_SELECTOR", "no-equals-sign")
    with pytest.raises(ValueError, match="key=value"):
        stage_op_tags("dense_reconstruction")


def test_the_k8s_executor_config_validates_without_a_cluster(k8s_defs):
    job = k8s_defs.resolve_job_def("inspection_job")
    run_config = {
        "execution": {
            "config": {
                "job_namespace": "bridge-pipeline",
                "max_concurrent": 4,
                "step_k8s_config": {
                    "container_config": {"resources": {"limits": {"memory": "4Gi"}}}
                },
            }
        }
    }
    resolved = validate_run_config(job, run_config)
    assert resolved["execution"]["k8s"]["max_concurrent"] == 4
    # a config the k8s executor does not take is refused (the check can fail)
    with pytest.raises(DagsterInvalidConfigError):
        validate_run_config(job, {"execution": {"config": {"max_concurrent": "many"}}})
    with pytest.raises(DagsterInvalidConfigError):
        validate_run_config(job, {"execution": {"config": {"multiprocess": {"max_concurrent": 2}}}})


def _walk(node, path=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _walk(value, (*path, str(key)))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from _walk(value, (*path, str(i)))
    else:
        yield path, node


def test_helm_values_parse_and_hold_no_password():
    text = VALUES.read_text()
    values = yaml.safe_load(text)
    assert isinstance(values, dict)
    for path, value in _walk(values):
        if re.search(r"password|passwd|secret_?key|token", path[-1], re.IGNORECASE):
            # only switches (generatePostgresqlPasswordSecret) may mention a password
            assert isinstance(value, bool), f"{'.'.join(path)} holds a value in values.yaml"
    assert "postgresqlPassword" not in text
    assert values["generatePostgresqlPasswordSecret"] is False
    assert values["global"]["postgresqlSecretName"]
    assert values["postgresql"]["enabled"] is False


def test_helm_values_deploy_this_code_location_on_the_shared_volume():
    values = yaml.safe_load(VALUES.read_text())
    assert values["runLauncher"]["type"] == "K8sRunLauncher"
    assert values["dagsterWebserver"]["service"]["type"] == "ClusterIP"
    assert values["ingress"]["enabled"] is False
    (dep,) = values["dagster-user-deployments"]["deployments"]
    assert dep["dagsterApiGrpcArgs"] == ["-m", "bridge_pipeline.definitions"]
    assert dep["port"] == 3030
    assert dep["includeConfigInLaunchedRuns"]["enabled"] is True
    env = {e["name"]: e["value"] for e in dep["env"]}
    assert env[EXECUTOR_ENV] == "k8s"
    assert env["BRIDGE_PIPELINE_LANDING"] == "/data/landing"
    assert env["BRIDGE_PIPELINE_STORE"] == "/data/store"
    (mount,) = dep["volumeMounts"]
    assert mount["mountPath"] == "/data"
    (volume,) = [v for v in dep["volumes"] if v["name"] == mount["name"]]
    assert volume["persistentVolumeClaim"]["claimName"]


def test_helm_run_queue_matches_the_local_instance():
    values = yaml.safe_load(VALUES.read_text())
    local = yaml.safe_load((PROJECT_ROOT / "dagster.yaml").read_text())
    queue = values["dagsterDaemon"]["runCoordinator"]
    assert queue["type"] == "QueuedRunCoordinator"
    limits = {
        t["key"]: t["limit"]
        for t in queue["config"]["queuedRunCoordinator"]["tagConcurrencyLimits"]
    }
    local_limits = {
        t["key"]: t["limit"] for t in local["run_coordinator"]["config"]["tag_concurrency_limits"]
    }
    assert limits["bridge_pipeline/heavy"] == local_limits["bridge_pipeline/heavy"] == 1
    assert limits["bridge_pipeline/inspection"] == local_limits["bridge_pipeline/inspection"] == 1
    (per_inspection,) = [
        t
        for t in queue["config"]["queuedRunCoordinator"]["tagConcurrencyLimits"]
        if t["key"] == "bridge_pipeline/inspection"
    ]
    assert per_inspection["value"] == {"applyLimitPerUniqueValue": True}
    # Dagster refuses the chart's concurrency pools/runs next to run-coordinator limits
    assert values["concurrency"]["enabled"] is False
    assert values["additionalInstanceConfig"]["concurrency"]["default_op_concurrency_limit"] >= 1


def test_dagster_k8s_is_pinned_with_the_matched_set():
    deps = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    pins = dict(d.split("==") for d in deps)
    core = pins["dagster"].split(".")
    lib = pins["dagster-k8s"].split(".")
    assert pins["dagster-k8s"] == pins["dagster-postgres"]
    # core 1.13.N <-> libraries 0.29.N (FACTS.md): same N, minor 16 apart
    assert lib[0] == "0" and int(lib[1]) == int(core[1]) + 16 and lib[2] == core[2]
