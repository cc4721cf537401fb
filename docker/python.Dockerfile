# syntax=docker/dockerfile:1
# The Python side, two targets from one file. From the repository's root:
#   docker build -f docker/python.Dockerfile --target worker  -t envopt-worker  .
#   docker build -f docker/python.Dockerfile --target learner -t envopt-learner .
# worker: python -m envopt.worker and the launcher (numpy and eclipse-zenoh, no torch);
# learner: training and evaluation (the torch extra: torch, torchrl, tensordict, matplotlib).
# Not built in CI (no Docker engine there): make lint checks it with hadolint.

FROM python:3.11-slim-bookworm AS base
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OMP_NUM_THREADS=1
RUN groupadd --gid 10001 envopt \
    && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin envopt
WORKDIR /app
COPY clients/python /app/clients/python

FROM base AS worker
RUN pip install /app/clients/python
USER 10001:10001
ENTRYPOINT ["python", "-m"]
CMD ["envopt.worker", "--help"]

FROM base AS learner
RUN pip install "/app/clients/python[torch]"
USER 10001:10001
ENTRYPOINT ["python", "-m"]
CMD ["envopt.train", "--help"]
