# The image every service of compose.yaml runs. Rendering is software EGL (Mesa), so no GPU.
FROM python:3.11-slim
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/*
ENV MUJOCO_GL=egl PYTHONUNBUFFERED=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY ad_arch ad_arch
COPY schemas schemas
COPY simulator simulator
COPY skills skills
COPY experiments experiments
# The services need the simulator (sim) and object_center (vision); certificates are made on the
# host with `ad certs` (secure) and figures drawn there too, so neither is in the image; web is
# the live web view (the compose file's `web` service, behind its profile).
RUN pip install --no-cache-dir '.[sim,vision,web]'
CMD ["ad", "--help"]
