# The approach's four skills in one process, a skill host (docs/hosts.md), over compose.yaml:
#
#   ad up -f compose.yaml -f compose.hosted.yaml          (or docker compose -f ... -f ... up)
#
# The host `skills` serves object_center, watch, orientation and approach over one zenoh session,
# handing data between them in process; every client sees the four skills as before. The four
# separate services are moved to the profile `separate`, so they do not start as well (two
# processes serving one skill would refuse each other).

x-ad: &ad
  image: ad_arch:latest
  build: .
  network_mode: host
  restart: on-failure:3

services:
  object_center:
    profiles: [separate]
  watch:
    profiles: [separate]
  orientation:
    profiles: [separate]
  approach:
    profiles: [separate]

  skills:
    <<: *ad
    command: ad run object_center watch orientation approach
    environment:
      AD_ZENOH_MODE: client
      AD_ZENOH_CONNECT: tcp/127.0.0.1:${AD_ROUTER_PORT:-7447}
      AD_ROBOT: ${AD_ROBOT:-b21}
      MUJOCO_GL: egl
    depends_on:
      router:
        condition: service_healthy
      memory:
        condition: service_healthy
      sim:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "ad", "alive", "skills/object_center", "skills/watch", "skills/orientation", "skills/approach"]
      start_period: 120s
      start_interval: 1s
      interval: 10s
      timeout: 5s
      retries: 3
