# The serving image: the base dependencies of pyproject.toml (onnxruntime, FastAPI; no torch, no [train] or
# [dev] extras) and the committed model bundle, run by a non-root user.
#   docker build -t freemotion .  &&  docker run --rm -p 8000:8000 freemotion
# Both install steps are docker/install-serving.sh, which tests/test_packaging.py runs in a fresh venv.
# Containers behind one address share their jobs in a Redis: -e FREEMOTION_JOB_STORE=redis://HOST:6379/0.

FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore
WORKDIR /src
COPY pyproject.toml README.md ./
COPY requirements requirements
COPY model model
COPY service service
COPY export export
COPY docker docker
RUN sh docker/install-serving.sh wheels /src /wheels

FROM python:3.11-slim
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_ROOT_USER_ACTION=ignore PYTHONUNBUFFERED=1 \
    FREEMOTION_BUNDLE=/opt/freemotion/bundle
# Bind mounts from the build stage: neither the wheels nor the script stays in a layer.
RUN --mount=type=bind,from=build,source=/wheels,target=/tmp/wheels \
    --mount=type=bind,from=build,source=/src/docker,target=/tmp/docker \
    sh /tmp/docker/install-serving.sh install /tmp/wheels
# A non-editable install has no bundle/ beside its sources: FREEMOTION_BUNDLE (above) points here. Root owns
# the files, so the serving user can read the model but not replace it.
COPY bundle /opt/freemotion/bundle
RUN useradd --create-home --uid 10001 freemotion
USER freemotion
WORKDIR /home/freemotion
EXPOSE 8000
# Slim images have no curl; urlopen raises (exit 1) on a refused connection or a non-2xx status.
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
CMD ["freemotion", "serve", "--host", "0.0.0.0", "--port", "8000"]
