# The Python worker's image (gymnasium with MuJoCo and Box2D), built from the repository root:
#   docker build -f deploy/docker/python.Dockerfile -t gprl-py-worker .
# The package is installed from its own metadata alone (py-worker/pyproject.toml pins every dependency, gymnasium's
# mujoco and box2d extras included), into a virtual environment that the runtime stage copies whole, so pip and
# the build's caches stay behind. Every dependency ships a manylinux wheel: no compiler is needed.
#
# The base image is pinned by tag and digest (the multi-platform index digest published for the tag; re-pin with
# `docker buildx imagetools inspect IMAGE:TAG`); both stages use it, so the venv's interpreter link resolves.
ARG PYTHON_IMAGE=python:3.11-slim-bookworm@sha256:a83ba18aef0f865b1a4a611c2cf460fe446f2795673bbb9fe43be570439e3b39

FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1
COPY py-worker /src/py-worker
RUN --mount=type=cache,target=/root/.cache/pip \
    python -m venv /opt/gprl \
    && /opt/gprl/bin/pip install /src/py-worker

FROM ${PYTHON_IMAGE}
RUN useradd --uid 10001 --user-group --no-create-home --home-dir /nonexistent \
        --shell /usr/sbin/nologin gprl
COPY --from=build /opt/gprl /opt/gprl
ENV PATH=/opt/gprl/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1
USER 10001:10001
# Fail the build, not the first run, if a MuJoCo or a Box2D environment cannot be made in this image.
RUN gprl-py-worker --check --env InvertedPendulum-v5 --env LunarLander-v3
# Its health is its coordinator's, as for the Rust worker; the probe reads the URL from the worker's command line.
HEALTHCHECK --interval=15s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-m", "gprl_py_worker.health", "--timeout", "4", "--of-worker"]
ENTRYPOINT ["gprl-py-worker"]
CMD ["--check"]
