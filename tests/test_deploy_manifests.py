"""The deployment files name only what exists and are valid where a checker exists.

* ``deploy/ray/raycluster.yaml`` and ``rayjob-*.yaml`` against KubeRay's published CRD schemas
  (``tests/data/kuberay/``), made strict as Kubernetes is: an undeclared field is an error;
* every ``doorpass ...`` command in them and in the robot's unit parses with the real CLI parser,
  every ``ray start`` flag with Ray's own, and images, Secrets, ConfigMaps, volumes and the cluster
  a RayJob selects are ones the files (and ``deploy/ray/Dockerfile``) define;
* ``deploy/ray/ray-up.yaml`` passes the checks ``ray up`` runs on a cluster config;
* ``deploy/robot/gateway.json5`` works as shipped: a real gateway over mutual TLS hears the robot's
  certificate, answers an operator's status query and nothing else, and ignores other peers.
"""

from __future__ import annotations

import copy
import json
import queue
import re
import shlex
import time
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import yaml

from doorpass.layout import PRIVILEGED_NAMES
from doorpass import __version__
from doorpass.cli import build_parser
from doorpass.commandline import ArgumentError
from doorpass.wire import EpisodeMark, Observation, decode_status, encode_observation

REPO = Path(__file__).resolve().parents[1]
RAY_DIR = REPO / "deploy/ray"
ROBOT_DIR = REPO / "deploy/robot"
KUBERNETES_FILES = sorted([*RAY_DIR.glob("raycluster*.yaml"), *RAY_DIR.glob("rayjob*.yaml")])
SCHEMAS = {"RayCluster": "ray.io_rayclusters.v1.json", "RayJob": "ray.io_rayjobs.v1.json"}
CORE_KINDS = {"ConfigMap", "PersistentVolumeClaim"}
"""Core Kubernetes objects the manifests hold beside KubeRay's (no schema of them is stored)."""
TOKEN_SECRET = "doorpass-ray-token"
"""The Secret of Ray's token, made by the user as docs/deploy.md says (kubectl create secret)."""
OBJECT_STORE_SECRET = "doorpass-object-store"
"""The optional Secret of the object store's credentials (docs/deploy.md)."""


def strict(schema):
    """``schema`` with ``additionalProperties: false`` on every object schema that lists
    ``properties`` and says nothing of others: Kubernetes rejects undeclared fields."""
    if isinstance(schema, list):
        return [strict(item) for item in schema]
    if not isinstance(schema, dict):
        return schema
    out = {key: strict(value) for key, value in schema.items()}
    if "properties" in out and "additionalProperties" not in out and not out.get("x-kubernetes-preserve-unknown-fields"):
        out["additionalProperties"] = False
    return out


@cache
def validator(kind: str):
    import jsonschema

    schema = json.loads((REPO / "tests/data/kuberay" / SCHEMAS[kind]).read_text())
    return jsonschema.Draft4Validator(strict(schema))  # OpenAPI 3.0 schemas are draft-4 JSON Schema


def schema_errors(document: dict) -> list[str]:
    """``path: message`` of every way ``document`` breaks its kind's schema."""
    errors = validator(document["kind"]).iter_errors(document)
    return sorted(f"{'.'.join(map(str, error.absolute_path))}: {error.message}" for error in errors)


@cache
def documents(path: Path) -> tuple[dict, ...]:
    return tuple(yaml.safe_load_all(path.read_text()))


def all_documents() -> list[tuple[Path, dict]]:
    return [(path, document) for path in KUBERNETES_FILES for document in documents(path)]


def of_kind(kind: str) -> list[dict]:
    return [copy.deepcopy(document) for _, document in all_documents() if document["kind"] == kind]


def pod_templates(cluster_spec: dict) -> dict[str, dict]:
    """Group name (``head`` for the head) -> its pod template spec."""
    groups = {"head": cluster_spec["headGroupSpec"]["template"]["spec"]}
    groups.update({group["groupName"]: group["template"]["spec"] for group in cluster_spec.get("workerGroupSpecs", [])})
    return groups


def parse_doorpass(command: list[str], where: str):
    """The parsed arguments of ``doorpass ...`` ``command``; fails naming ``where`` if it does not parse."""
    assert command[0].endswith("doorpass"), f"{where}: not a doorpass command: {shlex.join(command)}"
    try:
        return build_parser().parse_args(command[1:])
    except ArgumentError as error:
        raise AssertionError(f"{where}: {shlex.join(command)}: {error}") from None


def parse_ray_start(args: list[str], where: str) -> dict:
    """``ray start ARGS`` parsed by Ray's own command line; fails naming ``where`` if it does not."""
    import click
    from ray.scripts.scripts import start

    try:
        return start.make_context("ray start", list(args)).params
    except click.UsageError as error:
        raise AssertionError(f"{where}: ray start {shlex.join(args)}: {error.format_message()}") from None


def test_the_files_hold_a_raycluster_and_rayjobs_of_collection_training_and_evaluation():
    kinds = [document["kind"] for _, document in all_documents()]
    assert kinds.count("RayCluster") == 1 and kinds.count("RayJob") == 3
    commands = {shlex.split(job["spec"]["entrypoint"])[1] for job in of_kind("RayJob")}
    assert commands == {"collect", "train", "evaluator"}


def test_every_kuberay_object_is_valid_against_kuberays_crd_schema():
    for path, document in all_documents():
        where = f"{path.name} {document['kind']} {document.get('metadata', {}).get('name')}"
        assert document.get("metadata", {}).get("name"), f"{where}: no metadata.name"
        if document["kind"] in CORE_KINDS:
            assert document["apiVersion"] == "v1", where
            continue
        assert document["kind"] in SCHEMAS, f"{where}: a kind the test has no schema of"
        assert document["apiVersion"] == "ray.io/v1", where
        assert schema_errors(document) == [], where


def test_a_wrong_field_or_value_anywhere_fails_the_schema_check():
    """The check above can fail: misspelt fields at three depths, a number given as text, a mode
    KubeRay does not know."""
    cluster = of_kind("RayCluster")[0]
    spec = cluster["spec"]
    spec["headGroupSpec"]["rayStartParam"] = spec["headGroupSpec"].pop("rayStartParams")
    spec["headGroupSpec"]["template"]["spec"]["containers"][0]["volumeMount"] = [{"name": "store", "mountPath": "/data"}]
    spec["workerGroupSpecs"][0]["replicas"] = "4"
    spec["authOptions"]["mode"] = "password"
    spec["workerGroupSpecs"][1]["template"]["spec"]["tolerations"][0]["efect"] = "NoSchedule"
    errors = "\n".join(schema_errors(cluster))
    assert "spec.headGroupSpec: Additional properties are not allowed ('rayStartParam' was unexpected)" in errors
    assert "containers.0: Additional properties are not allowed ('volumeMount' was unexpected)" in errors
    assert "spec.workerGroupSpecs.0.replicas: '4' is not of type 'integer'" in errors
    assert "spec.authOptions.mode: 'password' is not one of ['disabled', 'token']" in errors
    assert "tolerations.0: Additional properties are not allowed ('efect' was unexpected)" in errors
    job = of_kind("RayJob")[0]
    job["spec"]["entryPoint"] = job["spec"].pop("entrypoint")
    assert schema_errors(job) == ["spec: Additional properties are not allowed ('entryPoint' was unexpected)"]


def test_the_cluster_uses_the_image_the_dockerfile_builds_token_auth_and_gpu_and_egl_groups():
    dockerfile = (RAY_DIR / "Dockerfile").read_text()
    image = re.search(r"docker build -f deploy/ray/Dockerfile -t (\S+) \.", dockerfile).group(1)
    base_ray = re.search(r"^FROM rayproject/ray:(\d+\.\d+\.\d+)", dockerfile, re.MULTILINE).group(1)
    assert image == f"doorpass:{__version__}"
    (cluster,) = of_kind("RayCluster")
    spec = cluster["spec"]
    assert spec["rayVersion"] == base_ray
    assert spec["authOptions"] == {"mode": "token", "secretName": TOKEN_SECRET}
    templates = pod_templates(spec)
    assert set(templates) == {"head", "rollouts", "training"}
    config_maps = {m["metadata"]["name"]: m["data"] for m in of_kind("ConfigMap")}
    claims = {c["metadata"]["name"] for c in of_kind("PersistentVolumeClaim")}
    for group, template in templates.items():
        (container,) = template["containers"]
        assert container["image"] == image, group
        sources = container.get("envFrom", [])
        env = {}
        for source in sources:
            if "configMapRef" in source:
                env.update(config_maps[source["configMapRef"]["name"]])  # a ConfigMap the files define
            else:
                assert source["secretRef"] == {"name": OBJECT_STORE_SECRET, "optional": True}, group
        assert env["MUJOCO_GL"] == "egl" and env["MLFLOW_TRACKING_URI"].startswith("http"), group
        for volume in template.get("volumes", []):
            if "persistentVolumeClaim" in volume:
                assert volume["persistentVolumeClaim"]["claimName"] in claims, group
        gpus = container["resources"]["limits"].get("nvidia.com/gpu")
        assert gpus == ("1" if group == "training" else None), group


def store_mounts(template: dict) -> set[str]:
    return {mount["mountPath"] for mount in template["containers"][0].get("volumeMounts", [])}


def test_every_rayjob_runs_a_doorpass_command_the_cli_parses_on_the_cluster_the_files_define():
    (cluster,) = of_kind("RayCluster")
    templates = pod_templates(cluster["spec"])
    for job in of_kind("RayJob"):
        where = f"RayJob {job['metadata']['name']}"
        assert job["spec"]["clusterSelector"] == {"ray.io/cluster": cluster["metadata"]["name"]}, where
        command = shlex.split(job["spec"]["entrypoint"])
        # KubeRay puts the entrypoint into a shell line of its submitter pod: no variables there.
        assert "$" not in job["spec"]["entrypoint"], where
        args = parse_doorpass(command, where)
        assert job["spec"]["metadata"]["doorpass_command"] == command[1], where
        store = getattr(args, "store", None)
        if store is not None and not store.startswith("s3://"):
            # The driver runs on the head; Ray Train workers read the store too.
            readers = ["head", "training"] if command[1] == "train" else ["head"]
            for group in readers:
                assert any(store.startswith(mount + "/") for mount in store_mounts(templates[group])), (where, group)


def test_every_ray_start_flag_of_the_cluster_exists():
    (cluster,) = of_kind("RayCluster")
    spec = cluster["spec"]
    groups = {"head": spec["headGroupSpec"], **{g["groupName"]: g for g in spec["workerGroupSpecs"]}}
    for name, group in groups.items():
        params = group["rayStartParams"]
        parse_ray_start([f"--{key}={value}" for key, value in params.items()], f"{name} rayStartParams")
    assert parse_ray_start(["--num-cpus=0"], "head")["num_cpus"] == 0


def ray_up_config() -> dict:
    return yaml.safe_load((RAY_DIR / "ray-up.yaml").read_text())


def test_the_ray_up_config_passes_rays_own_checks_and_its_commands_exist():
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = ray_up_config()
    assert config["provider"]["type"] == "local" and config["auth_mode"] == "token"
    assert config["provider"]["head_ip"] == "HEAD_IP" and config["provider"]["worker_ips"] == ["WORKER_IP_1", "WORKER_IP_2"]
    validate_config(prepare_config(config))  # what `ray up` runs first; raises on a bad config
    for key in ("head_start_ray_commands", "worker_start_ray_commands"):
        starts = [shlex.split(c) for c in config[key]]
        starts = [[word for word in c if not re.match(r"^[A-Z_]+=", word)] for c in starts]  # less VAR=value
        assert all(Path(c[0]).name == "ray" for c in starts), key
        assert [c[1] for c in starts] == ["stop", "start"], key
        params = parse_ray_start(starts[1][2:], key)
        assert "MUJOCO_GL=egl" in config[key][1] and params["head"] is (key == "head_start_ray_commands"), key
    assert "MLFLOW_TRACKING_URI=http" in config["head_start_ray_commands"][1]  # read by the jobs' drivers
    assert list(config["file_mounts"].values()) == ["."] and "~/doorpass" in config["setup_commands"][0]


def test_a_wrong_ray_up_field_fails_rays_check():
    import jsonschema
    from ray.autoscaler._private.util import prepare_config, validate_config

    config = ray_up_config()
    config["head_start_commands"] = config.pop("head_start_ray_commands")
    with pytest.raises(jsonschema.ValidationError, match="'head_start_commands' was unexpected"):
        validate_config(prepare_config(config))


def gateway_env() -> dict[str, str]:
    """The variables of ``deploy/robot/gateway.env`` (comments and blank lines skipped)."""
    env = {}
    for line in (ROBOT_DIR / "gateway.env").read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            name, _, value = line.partition("=")
            env[name.strip()] = value.strip()
    return env


def test_the_robots_unit_runs_a_gateway_command_the_cli_parses_with_the_env_files_values():
    unit = (ROBOT_DIR / "doorpass-gateway.service").read_text()
    (exec_start,) = [line.removeprefix("ExecStart=") for line in unit.splitlines() if line.startswith("ExecStart=")]
    env = gateway_env()
    used = set(re.findall(r"\$\{(\w+)\}", exec_start))
    assert used <= set(env), f"the unit uses variables gateway.env does not set: {used - set(env)}"
    command = re.sub(r"\$\{(\w+)\}", lambda found: env[found.group(1)], exec_start)
    args = parse_doorpass(shlex.split(command), "doorpass-gateway.service")
    assert (args.command, args.gateway_command) == ("gateway", "serve")
    assert str(args.config) == "/etc/doorpass/gateway.json5" and "EnvironmentFile=/etc/doorpass/gateway.env" in unit
    assert args.robot == env["DOORPASS_ROBOT"] and env["MLFLOW_TRACKING_URI"].startswith("http")


ROBOT = "r1"


@pytest.mark.slow
def test_the_robots_zenoh_configuration_as_shipped_hears_the_robot_answers_operators_and_drops_others(tmp_path):
    """gateway.json5 with its /etc/doorpass/ certificate paths pointed at certificates made here."""
    from wire_support import GatewayProcess, make_certificates, save_tiny_model, tls_config, zenoh_session  # torch

    certs = tmp_path / "certs"
    make_certificates(certs, ["gateway", f"robot-{ROBOT}", "operator", "intruder"])
    shipped = (ROBOT_DIR / "gateway.json5").read_text()
    assert shipped.count("/etc/doorpass/") == 6  # its own name, the CA, a key and a certificate twice
    (tmp_path / "gateway.json5").write_text(shipped.replace("/etc/doorpass/", f"{certs}/"))
    gateway = GatewayProcess(
        save_tiny_model(tmp_path / "model", "state"), ROBOT, tmp_path,
        ["--config", str(tmp_path / "gateway.json5")], listen="tls/localhost:{port}",
    )  # fmt: skip
    sessions: dict[str, object] = {}
    try:
        for name in (f"robot-{ROBOT}", "operator", "intruder"):
            sessions[name] = zenoh_session(gateway.port, tls_config(certs, name), "tls", "localhost")
        robot, operator, intruder = sessions.values()
        gateway.wait_ready(session=robot)
        chunks = {name: queue.Queue() for name in sessions}
        for name, session in sessions.items():
            session.declare_subscriber(f"doorpass/{ROBOT}/actions", lambda sample, q=chunks[name]: q.put(sample))
        time.sleep(0.5)

        def observation(session_id: int) -> bytes:
            state = np.full(20, 0.1, np.float32)
            return encode_observation(
                Observation(ROBOT, session_id, 1, time.time_ns(), EpisodeMark(0, 1, 0), True, state, np.zeros(len(PRIVILEGED_NAMES), np.float32))
            )

        def status(session) -> list[dict]:
            return [decode_status(r.ok.payload.to_bytes()) for r in session.get(f"doorpass/{ROBOT}/status", timeout=3.0)]

        for session_id, session in ((91, operator), (92, intruder)):
            session.put(f"doorpass/{ROBOT}/observation", observation(session_id))
        robot.put(f"doorpass/{ROBOT}/observation", observation(90))
        chunks[f"robot-{ROBOT}"].get(timeout=60)  # the robot's request is answered
        (seen,) = status(operator)  # an operator may read status
        # Only the robot's observation reached the gateway: taken, and nothing refused.
        assert (seen["observations"], seen["last_session"], seen["rejected_total"]) == (1, 90, 0)
        assert status(intruder) == []
        time.sleep(0.5)
        assert chunks["operator"].empty() and chunks["intruder"].empty()
    finally:
        for session in sessions.values():
            session.close()
        gateway.kill()
