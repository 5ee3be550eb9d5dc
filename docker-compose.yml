# hevbench on one machine: zenoh router, backend (+ its Rerun viewer), one worker with the
# virtual bench. Same commands as the README. Ports are published on the host's loopback only;
# serve HTTPS (HEVBENCH_TLS_CERT/HEVBENCH_TLS_KEY) to reach the console from other machines
# (docs/deployment.md).
#
#   docker compose up --build
#   docker compose logs backend | grep token=      # the one-time login URL (first start)
#   open http://127.0.0.1:8000/
#
# Everything talks through the router (tls/zenoh:7447, zenoh clients); multicast scouting is
# off everywhere. Containers on one Docker network are different hosts, so every zenoh link is
# mutual TLS (a client certificate signed by the site CA, the router's checked against the
# name `zenoh`) plus usrpwd: the one-shot `credentials` service makes each identity's usrpwd
# credentials, the CA and each identity's certificate at first start and keeps them afterwards
# (a certificate is made again when its host names change, when it expires within 30 days or
# when the CA is new); each service mounts only its own identity's folder. Rotation
# (docs/deployment.md): passwords `docker compose run --rm credentials sh -c "python -m
# realtime_worker credentials rotate --dir /credentials && chown -R 1000 /credentials"`; all
# certificates with a new CA: `docker compose run --rm credentials sh -c "rm -r
# /credentials/ca"`, `docker compose run --rm credentials`; then `docker compose restart`. The
# router applies the access control of docker/zenoh/router.json5. Backend and worker share no
# volume: the backend copies finished runs from the worker over zenoh.

x-hevbench: &hevbench
  build:
    context: .
    dockerfile: docker/Dockerfile
  image: hevbench:latest
  restart: unless-stopped

# An identity's credentials folder (made by the `credentials` service: usrpwd, dictionary,
# ca.pem, cert.pem, key.pem), read-only at /app/zenoh. The CA's key stays in the volume's ca/
# folder, which only the `credentials` service mounts.
x-identity: &identity
  type: volume
  source: zenoh-credentials
  target: /app/zenoh
  read_only: true

services:
  credentials:
    <<: *hevbench
    restart: "no"
    user: root   # writes the volume, then hands each folder to the image's user (uid 1000)
    # The certificates name the hosts the others connect to: the router `zenoh` (and the
    # host's loopback, for workers on the host network such as worker-can0), each other
    # service its own name.
    command:
      - sh
      - -c
      - >-
        python -m realtime_worker credentials init --dir /credentials
        --backend backend --bench virtual --router
        && python -m realtime_worker credentials certs --keep --dir /credentials
        --name router --host zenoh --host localhost --host 127.0.0.1
        && python -m realtime_worker credentials certs --keep --dir /credentials
        --name backend --host backend
        && python -m realtime_worker credentials certs --keep --dir /credentials
        --name worker-virtual --host worker-virtual
        && chown -R 1000 /credentials
    volumes:
      - zenoh-credentials:/credentials
    healthcheck:
      disable: true

  zenoh:
    image: eclipse/zenoh:1.10.2
    restart: unless-stopped
    command: ["--config", "/zenoh/router.json5"]
    volumes:
      - ./docker/zenoh/router.json5:/zenoh/router.json5:ro
      - {<<: *identity, target: /zenoh/credentials, volume: {subpath: router}}
    depends_on:
      credentials:
        condition: service_completed_successfully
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
      HEVBENCH_ZENOH_MODE: client
      HEVBENCH_ZENOH_CONNECT: '["tls/zenoh:7447"]'
      HEVBENCH_ZENOH_IDENTITY: /app/zenoh
    volumes:
      - backend-data:/app/data
      - {<<: *identity, volume: {subpath: backend}}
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
              "--data-dir", "/app/data", "--zenoh-mode", "client",
              "--zenoh-connect", "tls/zenoh:7447", "--zenoh-identity", "/app/zenoh"]
    volumes:
      - worker-virtual-data:/app/data
      - {<<: *identity, volume: {subpath: worker-virtual}}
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
  # port (over TLS too: the router's certificate names 127.0.0.1). Copy
  # configs/benches/socketcan_example.yaml, set `bench:` and the limits of the cell, and add
  # `--bench <its name>` and `&& python -m realtime_worker credentials certs --keep --dir
  # /credentials --name worker-<name> --host <the host's name>` to the credentials command
  # (identity worker-<name>; the subpath below and the router's access control name it too).
  # worker-can0:
  #   <<: *hevbench
  #   network_mode: host
  #   command: ["python", "-m", "realtime_worker", "serve",
  #             "--config", "configs/benches/socketcan_example.yaml", "--data-dir", "/app/data",
  #             "--zenoh-mode", "client", "--zenoh-connect", "tls/127.0.0.1:7447",
  #             "--zenoh-identity", "/app/zenoh"]
  #   volumes:
  #     - ./data/worker-can0:/app/data
  #     - {<<: *identity, volume: {subpath: worker-virtual}}   # worker-<its bench>
  #   cap_add: [SYS_NICE, IPC_LOCK, NET_ADMIN]
  #   ulimits:
  #     memlock: -1
  #     rtprio: 99
  #   depends_on:
  #     zenoh:
  #       condition: service_healthy

volumes:
  zenoh-credentials:
  backend-data:
  worker-virtual-data:
