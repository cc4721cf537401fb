# syntax=docker/dockerfile:1
# The Python side, two targets from one file. From the repository's root:
#   docker build -f docker/python.Dockerfile --target worker  -t envopt-worker  .
#   docker build -f docker/python.Dockerfile --target learner -t envopt-learner .
# worker: python -m envopt.worker and the launcher (numpy and eclipse-zenoh, no torch);
# learner: training and evaluation (the torch extra: torch, torchrl, tensordict, matplotlib).
# Both install the envopt-zenoh wheel, built in the first stage with maturin; it carries the
# daemon binary too (so `spawn_daemon=True` works in the learner image).
# Not built in CI (no Docker engine there): make lint checks it with hadolint; `make test`
# builds and checks the same wheel on the host (make wheel-check).

FROM rust:1.95-slim-bookworm AS wheel
WORKDIR /src
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv=3.11.* \
    && rm -rf /var/lib/apt/lists/* \
    && python3 -m venv /opt/maturin \
    && /opt/maturin/bin/pip install --no-cache-dir maturin==1.16.0
COPY Cargo.toml Cargo.lock ./
COPY protocol protocol
COPY server server
COPY clients/python clients/python
WORKDIR /src/clients/python
RUN /opt/maturin/bin/maturin build --release --out /wheels

FROM python:3.11-slim-bookworm AS base
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMP_NUM_THREADS=1
RUN groupadd --gid 10001 envopt \
    && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin envopt
WORKDIR /app
COPY --from=wheel /wheels /wheels

FROM base AS worker
RUN pip install --find-links /wheels envopt-zenoh==0.1.0
USER 10001:10001
ENTRYPOINT ["python", "-m"]
CMD ["envopt.worker", "--help"]

FROM base AS learner
RUN pip install --find-links /wheels "envopt-zenoh[torch]==0.1.0"
USER 10001:10001
ENTRYPOINT ["python", "-m"]
CMD ["envopt.train", "--help"]
