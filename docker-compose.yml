# hevbench on one machine: zenoh router, backend (+ its Rerun viewer), one worker with the
# virtual bench. Same commands as the README. Ports are published on the host's loopback only;
# put a TLS reverse proxy in front to reach the console from other machines
# (docs/deployment.md).
#
#   docker compose up --build
#   docker compose logs backend | grep token=      # the one-time login URL (first start)
#   open http://127.0.0.1:8000/
#
# Everything talks through the router (tcp/zenoh:7447); multicast scouting is off everywhere.

x-hevbench: &hevbench
  build:
    context: .
    dockerfile: docker/Dockerfile
  image: hevbench:latest
  restart: unless-stopped
  volumes:
    - hevbench-data:/app/data

services:
  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--config", "/zenoh/router.json5"]
    volumes:
      - ./docker/zenoh/router.json5:/zenoh/router.json5:ro
    ports:
      - "127.0.0.1:7447:7447"   # workers on the host network (see worker-can0) connect here
    healthcheck:
      test: ["CMD-SHELL", "wget -q -O /dev/null http://127.0.0.1:8000/@/local/router || exit 1"]
      interval: 5s
      timeout: 3s
      retries: 12

  backend:
    <<: *hevbench
    command: ["python", "-m", "backend"]
    environment:
      HEVBENCH_HOST: 0.0.0.0              # inside the container; published on 127.0.0.1 below
      HEVBENCH_PORT: "8000"
      HEVBENCH_DATA_DIR: /app/data
      HEVBENCH_DATABASE_PATH: /app/data/hevbench.sqlite3
      HEVBENCH_ZENOH_CONNECT: '["tcp/zenoh:7447"]'
      HEVBENCH_ZENOH_LISTEN: '["tcp/0.0.0.0:7450"]'
    ports:
      - "127.0.0.1:8000:8000"   # console + API + the Rerun viewer's page and stream (relayed)
    # Rerun (gRPC proxy 9876, web 9090) listens on the container's loopback only: browsers get
    # its page and live stream through the backend, with their session.
    depends_on:
      zenoh:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=3)"]
      interval: 5s
      timeout: 4s
      retries: 12
      start_period: 10s

  worker-virtual:
    <<: *hevbench
    command: ["python", "-m", "realtime_worker", "serve", "--config", "configs/benches/virtual.yaml",
              "--data-dir", "/app/data",
              "--zenoh-connect", "tcp/zenoh:7447", "--zenoh-listen", "tcp/0.0.0.0:7448"]
    # Real-time scheduling for the 1 kHz loop (the worker falls back without it and says so).
    cap_add: [SYS_NICE, IPC_LOCK]
    ulimits:
      memlock: -1
      rtprio: 99
    depends_on:
      zenoh:
        condition: service_healthy
      backend:
        condition: service_healthy   # so its first status lands in a running backend
    healthcheck:
      # Healthy once the backend sees the bench alive (liveliness token via the router).
      test: ["CMD", "python", "-c", "import json, urllib.request; h = json.load(urllib.request.urlopen('http://backend:8000/api/health', timeout=3)); assert h['benches_alive'] >= 1"]
      interval: 5s
      timeout: 4s
      retries: 12
      start_period: 15s

  # A worker on a real bench over SocketCAN (Linux host with can0 up:
  #   ip link set can0 type can bitrate 500000 && ip link set can0 up).
  # Host network so the container sees can0; it reaches the router on the published loopback
  # port. Copy configs/benches/socketcan_example.yaml, set `bench:` and the limits of the cell.
  # worker-can0:
  #   <<: *hevbench
  #   network_mode: host
  #   command: ["python", "-m", "realtime_worker", "serve",
  #             "--config", "configs/benches/socketcan_example.yaml", "--data-dir", "/app/data",
  #             "--zenoh-connect", "tcp/127.0.0.1:7447", "--zenoh-listen", "tcp/127.0.0.1:7449"]
  #   cap_add: [SYS_NICE, IPC_LOCK, NET_ADMIN]
  #   ulimits:
  #     memlock: -1
  #     rtprio: 99
  #   depends_on:
  #     zenoh:
  #       condition: service_healthy

volumes:
  hevbench-data:
