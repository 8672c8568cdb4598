"""The Docker image's serving install, checked without a Docker engine.

The Dockerfile's two install steps are docker/install-serving.sh (`wheels` in the build stage, `install` in the
runtime stage); the Dockerfile has no other pip command. This test lays out the build stage's sources as its
COPY lines do, runs the same two steps in a fresh virtual environment (the wheel installed non-editable, as in
the image), and starts `freemotion serve` from that environment with FREEMOTION_BUNDLE set, as the image does.

It needs the package index (pip's cache makes repeat runs faster) and takes a minute or two.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCKERFILE = REPO / "Dockerfile"
INSTALL_SCRIPT = REPO / "docker" / "install-serving.sh"
PACKAGES = ("model", "service", "export")  # pyproject's include list
IMAGE_PORT = 8000
READY_TIMEOUT_S = 120


def instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of a Dockerfile: comment lines dropped, continuation lines joined."""
    lines = [line for line in text.splitlines() if not line.lstrip().startswith("#")]
    joined = re.sub(r"\\\n\s*", " ", "\n".join(lines))
    return [
        (line.split(None, 1)[0].upper(), (line.split(None, 1) + [""])[1].strip())
        for line in joined.splitlines()
        if line.strip()
    ]


def stages(text: str) -> list[list[tuple[str, str]]]:
    """The instructions of each stage, FROM first."""
    result = []
    for instruction, args in instructions(text):
        if instruction == "FROM":
            result.append([])
        result[-1].append((instruction, args))
    return result


def exec_form(args: str) -> list[str]:
    """The JSON argument list of a CMD (or of HEALTHCHECK's CMD, after its options)."""
    return json.loads(args[args.index("[") :])


def healthcheck_command(text: str) -> list[str]:
    (args,) = [args for instruction, args in instructions(text) if instruction == "HEALTHCHECK"]
    return exec_form(args.split("CMD", 1)[1])


def script_calls(stage: list[tuple[str, str]]) -> list[list[str]]:
    """The install-serving.sh arguments of each RUN of a stage that calls it."""
    return [
        args.split(INSTALL_SCRIPT.name, 1)[1].split()
        for instruction, args in stage
        if instruction == "RUN" and INSTALL_SCRIPT.name in args
    ]


# ---------------------------------------------------------------- the Dockerfile, read
def test_dockerfile_is_a_slim_multi_stage_non_root_serving_image():
    text = DOCKERFILE.read_text()
    assert len(stages(text)) >= 2
    build, runtime = stages(text)[0], stages(text)[-1]
    assert all(re.fullmatch(r"python:3\.1[12]-slim( AS \w+)?", stage[0][1]) for stage in stages(text))

    # Every install goes through the script, which both the image and this test run.
    runs = [args for instruction, args in instructions(text) if instruction == "RUN"]
    assert not [args for args in runs if re.search(r"\bpip\b", args)]
    assert [call[0] for call in script_calls(build)] == ["wheels"]
    assert [call[0] for call in script_calls(runtime)] == ["install"]
    assert not re.search(r"torch|\[(train|dev)\]", " ".join(args for _, args in instructions(text)))

    users = [args for instruction, args in runtime if instruction == "USER"]
    assert users and users[-1] not in ("root", "0")
    env = " ".join(args for instruction, args in runtime if instruction == "ENV")
    bundle_dir = re.search(r"FREEMOTION_BUNDLE=(\S+)", env).group(1)
    assert ("COPY", f"bundle {bundle_dir}") in runtime
    assert ("EXPOSE", str(IMAGE_PORT)) in runtime
    cmd = [exec_form(args) for instruction, args in runtime if instruction == "CMD"]
    assert cmd[-1] == ["freemotion", "serve", "--host", "0.0.0.0", "--port", str(IMAGE_PORT)]
    assert f"127.0.0.1:{IMAGE_PORT}/healthz" in " ".join(healthcheck_command(text))


def test_dockerignore_keeps_local_state_out_of_the_context():
    ignored = set((REPO / ".dockerignore").read_text().split())
    assert {".venv", "runs", "data", ".git", "**/__pycache__", "tests"} <= ignored
    assert not ignored & {
        "bundle",
        "model",
        "service",
        "export",
        "docker",
        "requirements",
        "pyproject.toml",
        "README.md",
    }


# ---------------------------------------------------------------- dependencies: ranges and locks
def locked(path: Path) -> dict[str, list[str]]:
    """name -> its sha256 hashes, of a pip-compile --generate-hashes lock."""
    pins, name = {}, None
    for line in path.read_text().splitlines():
        if match := re.match(r"^([A-Za-z0-9_.-]+)==(\S+)", line):
            name = match.group(1).lower()
            pins[name] = []
        elif name and (match := re.search(r"--hash=sha256:([0-9a-f]{64})", line)):
            pins[name].append(match.group(1))
    return pins


def test_every_dependency_has_an_upper_bound_and_a_hashed_pin():
    import tomllib

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    base = project["dependencies"]
    extras = [spec for group in project["optional-dependencies"].values() for spec in group]
    for spec in base + extras:
        assert re.search(r"<|==", spec), f"{spec}: no upper bound"
    serve, ray, dev = (locked(REPO / "requirements" / f"{lock}.txt") for lock in ("serve", "ray", "dev"))
    name_of = lambda spec: re.split(r"[<>=!~ \[]", spec, maxsplit=1)[0].lower()  # noqa: E731
    assert {name_of(spec) for spec in base} <= set(serve)
    assert {name_of(spec) for spec in base + project["optional-dependencies"]["ray"]} <= set(ray)
    assert {name_of(spec) for spec in base + extras} <= set(dev)
    assert "torch" not in serve | ray and all(hashes for hashes in (*serve.values(), *ray.values(), *dev.values()))
    assert all(ray[name] == serve[name] for name in serve if name in ray)  # the serving pins, whichever lock


def test_the_readme_and_ci_install_through_the_locks():
    readme = (REPO / "README.md").read_text()
    blocks = re.findall(r"```\n(.*?)\n```", readme, re.S)
    serve_cmd = next(block for block in blocks if "freemotion serve" in block)
    test_cmd = next(block for block in blocks if "pytest" in block)
    assert "--require-hashes -r requirements/serve.txt" in serve_cmd and "--no-deps -e ." in serve_cmd
    assert "--require-hashes -r requirements/dev.txt" in test_cmd and "--no-deps -e ." in test_cmd
    ci = [
        re.sub(r"--no-input --progress-bar off ", "", line) for line in (REPO / ".ci" / "run").read_text().splitlines()
    ]
    slow_run = ".venv/bin/python -m pytest -q -m slow"  # the tests the default run leaves out, named in the README
    assert ci[-2:] == [f"({test_cmd})", slow_run] and f"`{slow_run}`" in readme  # a subshell: its failure stops CI
    assert "--require-hashes" in INSTALL_SCRIPT.read_text()


# ---------------------------------------------------------------- the serving install, run
def copy_build_sources(dest: Path) -> None:
    """Lay out what the build stage's COPY lines put in its WORKDIR (no caches, as .dockerignore drops them)."""
    for instruction, args in stages(DOCKERFILE.read_text())[0]:
        if instruction != "COPY":
            continue
        *sources, target = args.split()
        for source in sources:
            into = dest / target / source if target.endswith("/") else dest / target
            if (REPO / source).is_dir():
                shutil.copytree(REPO / source, into, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                into.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(REPO / source, into)


def run(command: list, env: dict, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(part) for part in command], env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope="module")
def serving(tmp_path_factory):
    """A fresh venv (no system site packages) holding the serving install, as the image's two steps make it."""
    root = tmp_path_factory.mktemp("packaging")
    src, wheels, venv = root / "src", root / "wheels", root / "venv"
    copy_build_sources(src)
    subprocess.run([sys.executable, "-m", "venv", venv], check=True)
    # The venv first on PATH is what activating it does; the script's `python` is then the venv's.
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env['PATH']}"
    for call in (["wheels", src, wheels], ["install", wheels]):
        done = run(["sh", INSTALL_SCRIPT, *call], env, cwd=root)
        assert done.returncode == 0, (
            f"install-serving.sh {call[0]} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        )
    return {"root": root, "src": src, "wheels": wheels, "venv": venv, "env": env}


@pytest.mark.slow
def test_the_wheel_holds_the_packages_and_nothing_else(serving):
    (wheel,) = serving["wheels"].glob("freemotion-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top_levels = {name.split("/")[0] for name in names if not name.split("/")[0].endswith(".dist-info")}
    assert top_levels == set(PACKAGES)
    subpackages = {
        str(init.parent.relative_to(serving["src"]))
        for package in PACKAGES
        for init in (serving["src"] / package).rglob("__init__.py")
    }
    assert subpackages <= {str(Path(name).parent) for name in names if name.endswith("/__init__.py")}
    assert not [name for name in names if name.endswith((".onnx", ".pyc")) or "tokenizer.json" in name]
    assert not [path.name for path in serving["wheels"].glob("*.whl") if path.name.lower().startswith("torch")]


@pytest.mark.slow
def test_the_install_is_torch_free_and_imports_from_site_packages(serving):
    python = serving["venv"] / "bin" / "python"
    no_torch = run([python, "-c", "import torch"], serving["env"], cwd=serving["root"])
    assert no_torch.returncode != 0 and "No module named 'torch'" in no_torch.stderr

    # cwd is outside the repository, so these can only come from the venv.
    where = run(
        [
            python,
            "-c",
            "import model.skeleton, model.features, service.app, export.bundle; "
            "print(model.skeleton.__file__, service.app.__file__)",
        ],
        serving["env"],
        cwd=serving["root"],
    )
    assert where.returncode == 0, where.stderr
    site_packages = str(serving["venv"] / "lib")
    assert all(path.startswith(site_packages) and "site-packages" in path for path in where.stdout.split())


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def status_of(url: str, body: dict | None = None, timeout: float = 5) -> tuple[int, bytes]:
    request = urllib.request.Request(
        url, data=None if body is None else json.dumps(body).encode(), headers={"Content-Type": "application/json"}
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as error:
        return error.code, error.read()


@pytest.mark.slow
def test_an_install_without_a_bundle_says_what_to_set(serving):
    """A wheel carries no bundle: `freemotion serve` stops at start-up and names the variable to set."""
    env = {key: value for key, value in serving["env"].items() if key != "FREEMOTION_BUNDLE"}
    done = run(
        [serving["venv"] / "bin" / "freemotion", "serve", "--port", str(free_port())],
        env,
        cwd=serving["root"],
        timeout=120,
    )
    assert done.returncode != 0
    assert "FREEMOTION_BUNDLE" in done.stderr and "no model bundle" in done.stderr, done.stderr[-2000:]


@pytest.mark.slow
def test_the_server_starts_from_the_install_and_generates(serving):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    env = {**serving["env"], "FREEMOTION_BUNDLE": str(REPO / "bundle"), "FREEMOTION_THREADS": "1"}
    log_path = serving["root"] / "server.log"
    healthcheck = healthcheck_command(DOCKERFILE.read_text())
    # The image's check, pointed at this server: its `python` is the venv's, its port this one.
    healthcheck = [str(serving["venv"] / "bin" / healthcheck[0])] + [
        part.replace(f":{IMAGE_PORT}/", f":{port}/") for part in healthcheck[1:]
    ]
    assert any(f":{port}/healthz" in part for part in healthcheck)

    with open(log_path, "w") as log:
        server = subprocess.Popen(
            [serving["venv"] / "bin" / "freemotion", "serve", "--host", "127.0.0.1", "--port", str(port)],
            env=env,
            cwd=serving["root"],
            stdout=log,
            stderr=log,
        )
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while True:
            assert server.poll() is None, f"the server exited ({server.returncode}):\n{log_path.read_text()[-4000:]}"
            try:
                if status_of(f"{base}/healthz")[0] == 200 and status_of(f"{base}/readyz")[0] == 200:
                    break
            except OSError:
                pass  # not listening yet
            assert time.monotonic() < deadline, f"not ready after {READY_TIMEOUT_S} s:\n{log_path.read_text()[-4000:]}"
            time.sleep(0.5)

        status, body = status_of(
            f"{base}/v1/motions",
            {"text": "two people shake hands", "persons": 2, "steps": 5, "duration": 1},
            timeout=120,
        )
        assert status == 200, body[:2000]
        motion = json.loads(body)
        assert len(motion["persons"]) == 2
        assert all(len(person["joints"]) == motion["frames"] for person in motion["persons"])

        # The viewer and the three.js files its page imports come from the installed package.
        for path in (
            "/viewer/",
            "/viewer/viewer.js",
            "/viewer/vendor/three/build/three.module.js",
            "/viewer/vendor/three/build/three.core.js",
            "/viewer/vendor/three/LICENSE",
            "/viewer/vendor/three/examples/jsm/loaders/GLTFLoader.js",
        ):
            assert status_of(base + path)[0] == 200, path

        check = run(healthcheck, env, cwd=serving["root"], timeout=30)
        assert check.returncode == 0, check.stderr
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
    assert run(healthcheck, env, cwd=serving["root"], timeout=30).returncode != 0  # and it fails once down
