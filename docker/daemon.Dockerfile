# syntax=docker/dockerfile:1
# The envopt daemon: built with cargo, run from a slim image with the binary only, as a
# non-root user. From the repository's root:
#   docker build -f docker/daemon.Dockerfile -t envopt-daemon .
#   docker run --rm -p 7447:7447 envopt-daemon
# Not built in CI (no Docker engine there): make lint checks it with hadolint.

FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
# The workspace's manifests and sources; target/ and the Python side stay out (.dockerignore).
COPY Cargo.toml Cargo.lock ./
COPY protocol protocol
COPY server server
RUN cargo build --release --locked --bin envopt

FROM debian:bookworm-slim
# glibc, libm and libgcc_s are all the binary links against (ldd), and the slim image has them.
RUN groupadd --system --gid 10001 envopt \
    && useradd --system --uid 10001 --gid 10001 --no-create-home --shell /usr/sbin/nologin envopt
COPY --from=build /src/target/release/envopt /usr/local/bin/envopt
COPY docker/zenoh.json5 /etc/envopt/zenoh.json5
USER 10001:10001
EXPOSE 7447
ENTRYPOINT ["envopt"]
# Listen on every interface of the container (the host decides what reaches it: see the
# README's "Deploying on many hosts" on what an open endpoint exposes).
CMD ["serve", "--listen", "tcp/0.0.0.0:7447"]
