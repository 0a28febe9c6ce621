# fieldbci field trial in a container: the shim vehicles, MAVSDK controllers, radio, MCAP log.
# Build from the repository root:  docker build -f docker/Dockerfile -t fieldbci .
# Run:                             docker run --rm -v "$PWD/flightlogs:/app/flightlogs" fieldbci
# (default: `fieldbci fly missions/spiral_5.yaml`; any fieldbci command line works instead).
FROM python:3.11.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

# libgomp1: torch's CPU kernels; libstdc++ comes with the base image (JSBSim, MAVSDK's C++ core).
RUN apt-get update \
    && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 pilot
WORKDIR /app

# The same steps as the Makefile's venv target: torch pinned first (CPU build), then the project.
COPY pyproject.toml README.md ./
COPY fieldbci ./fieldbci
RUN python -m venv /opt/venv \
    && /opt/venv/bin/pip install --quiet --upgrade pip \
    && /opt/venv/bin/pip install --quiet --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
    && /opt/venv/bin/pip install --quiet .
ENV PATH=/opt/venv/bin:$PATH

COPY missions ./missions
RUN mkdir -p /app/flightlogs && chown -R pilot:pilot /app
USER pilot

# MAVLink stays on the container's loopback: vehicles and controllers share this process.
ENTRYPOINT ["fieldbci"]
CMD ["fly", "missions/spiral_5.yaml"]
