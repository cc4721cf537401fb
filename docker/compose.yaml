# envopt on several containers: the daemon (its own zenoh router), a learner training against
# it, and a decentralized fleet: a launcher that creates a lockstep world and runs its episodes,
# and N obstacle workers (deploy.replicas), each claiming a free obstacle of that world
# (python -m envopt.worker --obstacle auto). From the repository's root:
#   docker compose -f docker/compose.yaml up daemon learner            # train (runs/ in a volume)
#   ENVOPT_WORKERS=10 docker compose -f docker/compose.yaml --profile fleet up daemon launcher worker
# Settings (environment variables, default in brackets): ENVOPT_OBSTACLES [10] obstacles of the
# trained or rolled-out worlds; ENVOPT_WORKERS [10] worker replicas, one per obstacle of the
# fleet's world; ENVOPT_WORLD [fleet] that world's id; ENVOPT_POLICIES [./policies] a folder
# holding ENVOPT_POLICY [policy.npz] (python -m envopt.export); ENVOPT_EPISODES [20].
# TLS (read the README's "TLS, mutual TLS and access control" first): put the certificates and
# the zenoh files in ENVOPT_CERTS [./certs], mounted at /certs everywhere, then set
# ENVOPT_LISTEN=tls/0.0.0.0:7447, ENVOPT_DAEMON_CONFIG=/certs/daemon.json5 (e.g. from
# python -m envopt.acl), ENVOPT_ENDPOINT=tls/daemon:7447 and ENVOPT_ZENOH_CONFIG=/certs/client.json5
# (envopt.acl.client_config; one per role, the workers' common names as the ACL names them).
# Without TLS the daemon's port is open to whoever reaches it. Not run in CI (no Docker engine there): make lint checks this
# file against the Compose Specification's JSON schema. The project name is the folder's
# (docker) unless -p is given: the schema make lint checks against (May 2021) has no top-level
# name.

services:
  daemon:
    build:
      context: ..
      dockerfile: docker/daemon.Dockerfile
    image: envopt-daemon
    command:
      - serve
      - --listen
      - "${ENVOPT_LISTEN:-tcp/0.0.0.0:7447}"
      - --zenoh-config
      - "${ENVOPT_DAEMON_CONFIG:-/etc/envopt/zenoh.json5}"
    volumes:
      - "${ENVOPT_CERTS:-./certs}:/certs:ro"
    restart: unless-stopped

  learner:
    build:
      context: ..
      dockerfile: docker/python.Dockerfile
      target: learner
    image: envopt-learner
    command:
      - envopt.train
      - --scenario
      - online
      - --obstacles
      - "${ENVOPT_OBSTACLES:-10}"
      - --endpoint
      - "${ENVOPT_ENDPOINT:-tcp/daemon:7447}"
      - --out
      - /runs/online
      - --no-progress
    environment:
      ENVOPT_ZENOH_CONFIG: "${ENVOPT_ZENOH_CONFIG:-}"
    volumes:
      - runs:/runs
      - "${ENVOPT_CERTS:-./certs}:/certs:ro"
    depends_on:
      - daemon

  launcher:
    profiles: ["fleet"]
    build:
      context: ..
      dockerfile: docker/python.Dockerfile
      target: worker
    image: envopt-worker
    command:
      - envopt.rollout
      - --policy
      - "/policies/${ENVOPT_POLICY:-policy.npz}"
      - --obstacles
      - "${ENVOPT_WORKERS:-10}"
      - --world
      - "${ENVOPT_WORLD:-fleet}"
      - --external-workers
      - --episodes
      - "${ENVOPT_EPISODES:-20}"
      - --endpoint
      - "${ENVOPT_ENDPOINT:-tcp/daemon:7447}"
      - --out
      - /runs/rollout
    environment:
      ENVOPT_ZENOH_CONFIG: "${ENVOPT_ZENOH_CONFIG:-}"
    volumes:
      - "${ENVOPT_POLICIES:-./policies}:/policies:ro"
      - runs:/runs
      - "${ENVOPT_CERTS:-./certs}:/certs:ro"
    depends_on:
      - daemon

  worker:
    profiles: ["fleet"]
    image: envopt-worker
    command:
      - envopt.worker
      - --policy
      - "/policies/${ENVOPT_POLICY:-policy.npz}"
      - --world
      - "${ENVOPT_WORLD:-fleet}"
      - --obstacle
      - auto
      - --endpoint
      - "${ENVOPT_ENDPOINT:-tcp/daemon:7447}"
    environment:
      ENVOPT_ZENOH_CONFIG: "${ENVOPT_ZENOH_CONFIG:-}"
    volumes:
      - "${ENVOPT_POLICIES:-./policies}:/policies:ro"
      - "${ENVOPT_CERTS:-./certs}:/certs:ro"
    deploy:
      replicas: ${ENVOPT_WORKERS:-10}
    restart: on-failure
    depends_on:
      - launcher

volumes:
  runs: {}
