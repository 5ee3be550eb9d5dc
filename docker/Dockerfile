# One image for the backend and the workers: the project installed as the README installs it,
# its model compiled with mypyc (setup.py) in a build stage that has the C compiler.
#   docker compose build
FROM python:3.11-slim-bookworm AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY realtime_worker ./realtime_worker
COPY backend ./backend
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
# can-utils: candump/cansend for checking a SocketCAN bench from inside the container;
# openssl: `credentials certs` (the compose `credentials` service makes the TLS certificates).
RUN apt-get update \
    && apt-get install -y --no-install-recommends can-utils openssl \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
RUN --mount=type=bind,from=build,source=/wheels,target=/wheels pip install /wheels/*.whl
# Data the processes read at run time (the package holds code only).
COPY frontend ./frontend
COPY configs ./configs
COPY cycles ./cycles
COPY maps ./maps
RUN useradd --create-home --uid 1000 hevbench && mkdir -p /app/data && chown hevbench /app/data
USER hevbench
EXPOSE 8000 9090 9876
CMD ["python", "-m", "backend"]
