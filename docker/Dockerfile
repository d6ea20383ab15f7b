# explorer-server (and, as target `agent`, explorer-agent) in containers.
#
#   docker build -f docker/Dockerfile -t explorer-server .            # from the repository root
#   docker run --rm -p 50051:50051 explorer-server
#
# Not built on the development machines (they have no Docker engine); kept minimal. The build
# context is the repository root; docker/Dockerfile.dockerignore keeps build outputs out of it.

# ---- build the server -------------------------------------------------------------------------
FROM rust:1-slim-bookworm AS builder
WORKDIR /src
# protoc comes from the protoc-bin-vendored crate, so no system protobuf is needed; gcc (in
# this image) builds ring for rustls, and with make it builds jemalloc, the server's allocator.
RUN apt-get update \
    && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/*
COPY . .
RUN cargo build --release --locked -p explorer-server \
    && cp target/release/explorer-server /usr/local/bin/explorer-server

# ---- server runtime ---------------------------------------------------------------------------
FROM debian:bookworm-slim AS server
RUN useradd --system --uid 10001 explorer
COPY --from=builder /usr/local/bin/explorer-server /usr/local/bin/explorer-server
USER explorer
EXPOSE 50051 9090
# Inside a container the server must listen beyond loopback; give it --auth-token-file and
# --tls-cert/--tls-key (or keep the port unpublished) before exposing it to a network.
ENTRYPOINT ["explorer-server"]
CMD ["serve", "--addr", "0.0.0.0:50051"]

# ---- the agent (libtorch from PyPI's torch wheel, as scripts/setup-torch.sh does) --------------
FROM rust:1-bookworm AS agent-builder
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . .
ENV EXPLORER_VENV=/opt/venv
RUN scripts/setup-torch.sh \
    && . /opt/venv/bin/activate \
    && LIBTORCH_USE_PYTORCH=1 cargo build --release --locked -p explorer-agent \
    && cp target/release/explorer-agent /usr/local/bin/explorer-agent

FROM debian:bookworm-slim AS agent
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3 libgomp1 \
    && rm -rf /var/lib/apt/lists/*
# The binary's rpath points at torch's lib directory inside /opt/venv.
COPY --from=agent-builder /opt/venv /opt/venv
COPY --from=agent-builder /usr/local/bin/explorer-agent /usr/local/bin/explorer-agent
ENTRYPOINT ["explorer-agent"]

# The default target is the server.
FROM server
