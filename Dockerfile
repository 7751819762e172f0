# The image every service of compose.yaml runs. Rendering is software EGL (Mesa), so no GPU.
FROM python:3.11-slim
# The services run as the unprivileged user `ad`. Its uid is 1000, the first user of most hosts, so
# the files a host bind-mounts read-only (the secure profile's keys, mode 0600) stay readable. The
# memory's directory is made here, owned by `ad`: a named volume mounted on it starts with that
# ownership, so the memory can write its records.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libegl1 libgl1 libgles2 libegl-mesa0 libgl1-mesa-dri \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 1000 --user-group ad \
    && mkdir -p /var/lib/ad_arch/memory \
    && chown -R ad:ad /var/lib/ad_arch
ENV MUJOCO_GL=egl PYTHONUNBUFFERED=1
WORKDIR /app
# The compose files too: the package's copies (ad_arch/launcher/project/) are links to them.
COPY pyproject.toml README.md compose.yaml compose.secure.yaml ./
COPY ad_arch ad_arch
COPY schemas schemas
COPY simulator simulator
COPY skills skills
COPY experiments experiments
# The services need the simulator (sim) and object_center (vision); certificates are made on the
# host with `ad certs` (secure) and figures drawn there too, so neither is in the image; web is
# the live web view (the compose file's `web` service, behind its profile).
RUN pip install --no-cache-dir '.[sim,vision,web]'
# `ad`, by number: a runtime that checks for a non-root user (runAsNonRoot) cannot resolve names.
USER 1000:1000
WORKDIR /home/ad
CMD ["ad", "--help"]
