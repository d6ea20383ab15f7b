# docker compose -f docker/compose.yaml up            # the server
# docker compose -f docker/compose.yaml --profile agent up   # the server and the agent
#
# Not run on the development machines (they have no Docker engine).
services:
  explorer-server:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: server
    image: explorer-server
    command: ["serve", "--addr", "0.0.0.0:50051", "--metrics-addr", "0.0.0.0:9090"]
    environment:
      RUST_LOG: info
    # Published on the host's loopback only; the server has no token or TLS configured here.
    ports:
      - "127.0.0.1:50051:50051"
      - "127.0.0.1:9090:9090"
    stop_signal: SIGTERM
    stop_grace_period: 15s

  explorer-agent:
    profiles: ["agent"]
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: agent
    image: explorer-agent
    # Trains at level D0 into the `results` volume; override `command` for eval or report.
    command: ["train", "--level", "d0", "--run-dir", "/results/d0"]
    volumes:
      - results:/results
    environment:
      EXPLORER_SERVER: http://explorer-server:50051
    depends_on:
      - explorer-server

volumes:
  results:
