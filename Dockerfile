# Stub until the service lands: the image holds the serving install only (no torch, no training code's
# dependencies). The service change adds the bundle, EXPOSE, `CMD ["serve", ...]` and a HEALTHCHECK on
# /healthz.

FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY model model
COPY service service
COPY export export
RUN pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim
RUN useradd --create-home --uid 10001 freemotion
# The wheels are bind-mounted from the build stage, so none of them stays in a layer.
RUN --mount=type=bind,from=build,source=/wheels,target=/wheels \
    pip install --no-cache-dir --no-index --find-links /wheels freemotion
USER freemotion
WORKDIR /home/freemotion
ENTRYPOINT ["freemotion"]
CMD ["--help"]
