# merrow's vehicle runtime as a BlueOS-style extension for the companion computer
# (Raspberry Pi 4/5, Jetson: linux/arm64). Core install only: no simulator ray caster,
# console or plotting. Build (not done in CI):
#   docker buildx build --platform linux/arm64 -t merrow/vehicle:0.1.0 --load .
FROM python:3.11-slim-bookworm AS build
# ruckig has no linux-aarch64 wheel: it builds from source with cmake and a C++ compiler.
RUN apt-get update \
    && apt-get install -y --no-install-recommends cmake g++ \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY pyproject.toml README.md ./
COPY merrow merrow
COPY planner planner
COPY control control
COPY mapping mapping
COPY estimation estimation
COPY sim sim
COPY vehicle vehicle
COPY launch_configs launch_configs
RUN python -m pip wheel --no-cache-dir --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
COPY --from=build /wheels /wheels
RUN python -m pip install --no-cache-dir /wheels/*.whl && rm -rf /wheels
RUN useradd --create-home --uid 1000 merrow
USER merrow
WORKDIR /home/merrow
# The runtime config and the run outputs live on the host.
VOLUME ["/home/merrow/config", "/home/merrow/runs"]
LABEL version="0.1.0"
LABEL type="other"
LABEL tags='["navigation", "autonomy", "inspection"]'
LABEL requirements="core >= 1.1"
LABEL permissions='{"NetworkMode": "host", "HostConfig": {"Binds": ["/usr/blueos/extensions/merrow/config:/home/merrow/config", "/usr/blueos/extensions/merrow/runs:/home/merrow/runs"], "NetworkMode": "host"}}'
# MAVLink from BlueOS's router (udpin:0.0.0.0:14550 or a tcp: endpoint) is set in the runtime config.
CMD ["merrow", "vehicle", "/home/merrow/config/runtime.yaml"]
