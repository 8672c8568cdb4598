"""The Kubernetes manifests (deploy/kubernetes) against what they deploy: the image's port and user (the
Dockerfile), the probes' routes (the app), every environment variable a real setting with a valid value,
and the job store the pods share (the Redis of redis.yaml)."""

from pathlib import Path
from urllib.parse import urlsplit

import yaml
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import DEFAULT_BUNDLE, Settings

REPO = Path(__file__).resolve().parents[1]
MANIFESTS = REPO / "deploy" / "kubernetes"


def documents() -> dict:
    """(kind, name) -> the manifest."""
    found = {}
    for path in sorted(MANIFESTS.glob("*.yaml")):
        for document in yaml.safe_load_all(path.read_text()):
            found[document["kind"], document["metadata"]["name"]] = document
    return found


def service_env(manifests: dict) -> dict:
    (container,) = manifests["Deployment", "freemotion"]["spec"]["template"]["spec"]["containers"]
    return {item["name"]: item["value"] for item in container["env"]}


def test_the_deployment_runs_the_image_as_the_dockerfile_builds_it(monkeypatch):
    manifests = documents()
    assert set(manifests) == {
        ("Deployment", "freemotion"),
        ("Service", "freemotion"),
        ("HorizontalPodAutoscaler", "freemotion"),
        ("Deployment", "freemotion-redis"),
        ("Service", "freemotion-redis"),
    }
    pod = manifests["Deployment", "freemotion"]["spec"]["template"]["spec"]
    (container,) = pod["containers"]
    dockerfile = (REPO / "Dockerfile").read_text()
    assert f"EXPOSE {container['ports'][0]['containerPort']}" in dockerfile
    assert f"--uid {pod['securityContext']['runAsUser']}" in dockerfile
    env = service_env(manifests)
    fields = {f"FREEMOTION_{name.upper()}": name for name in Settings.model_fields}
    assert set(env) <= set(fields), set(env) - set(fields)
    for name, value in env.items():  # read as the container reads them
        monkeypatch.setenv(name, value)
    settings = Settings()
    assert settings.allowed_hosts == ["*"]
    assert pod["terminationGracePeriodSeconds"] > settings.drain_timeout  # in-flight motions drain first
    assert float(container["resources"]["requests"]["cpu"]) == settings.threads  # a thread per core
    for name in ("freemotion", "freemotion-redis"):
        assert (
            manifests["Service", name]["spec"]["selector"]
            == manifests["Deployment", name]["spec"]["selector"]["matchLabels"]
        )


def test_the_pods_share_their_jobs_in_the_redis_beside_them():
    manifests = documents()
    store = urlsplit(service_env(manifests)["FREEMOTION_JOB_STORE"])
    (port,) = manifests["Service", "freemotion-redis"]["spec"]["ports"]
    (redis,) = manifests["Deployment", "freemotion-redis"]["spec"]["template"]["spec"]["containers"]
    assert store.scheme == "redis" and (store.hostname, store.port) == ("freemotion-redis", port["port"])
    assert redis["ports"][0]["name"] == port["targetPort"]
    assert manifests["Deployment", "freemotion-redis"]["spec"]["replicas"] == 1  # one store for every pod


def test_the_probes_ask_the_routes_that_answer_them():
    (container,) = documents()["Deployment", "freemotion"]["spec"]["template"]["spec"]["containers"]
    probes = [container[probe]["httpGet"]["path"] for probe in ("readinessProbe", "livenessProbe", "startupProbe")]
    assert probes == ["/readyz", "/healthz", "/readyz"]  # ready: the bundle is loaded and verified (503 before)
    with TestClient(
        create_app(Settings(bundle=DEFAULT_BUNDLE, allowed_hosts=["*"])), base_url="http://freemotion.default.svc"
    ) as client:
        assert all(client.get(path).status_code == 200 for path in probes)


def test_the_autoscaler_scales_the_deployment():
    manifests = documents()
    autoscaler = manifests["HorizontalPodAutoscaler", "freemotion"]["spec"]
    deployment = manifests["Deployment", "freemotion"]
    assert autoscaler["scaleTargetRef"]["name"] == deployment["metadata"]["name"]
    assert 1 <= autoscaler["minReplicas"] <= deployment["spec"]["replicas"] <= autoscaler["maxReplicas"]
    (metric,) = autoscaler["metrics"]
    assert metric["resource"]["name"] == "cpu" and 0 < metric["resource"]["target"]["averageUtilization"] < 100


def test_the_ray_config_deploys_the_app_with_its_settings():
    from ray.serve.schema import ServeDeploySchema

    from service import ray_app

    config = ServeDeploySchema(**yaml.safe_load((REPO / "deploy" / "ray" / "serve.yaml").read_text()))
    (application,) = config.applications
    module, builder = application.import_path.split(":")
    assert (module, builder) == (ray_app.__name__, ray_app.build.__name__)
    settings = Settings(**application.args)  # as build() reads them
    options = ray_app.deployment_options(settings)
    scaling = options["autoscaling_config"]
    assert (scaling.min_replicas, scaling.max_replicas) == (settings.ray_min_replicas, settings.ray_max_replicas)
    assert scaling.target_ongoing_requests == settings.ray_target_ongoing_requests
    assert "num_replicas" not in options and options["ray_actor_options"] == {"num_cpus": settings.threads}
    assert options["backpressure_config"].status_code == 429  # as the server's own queue refuses
    assert options["backpressure_config"].retry_after_s == settings.ray_retry_after


def test_equal_replica_bounds_are_a_fixed_count():
    from service.ray_app import deployment_options

    options = deployment_options(Settings(ray_min_replicas=3, ray_max_replicas=3))
    assert options["num_replicas"] == 3 and "autoscaling_config" not in options
