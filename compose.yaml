# The whole system: router, simulator (standing in for the robot's sensor and actuator servers),
# long-term memory, and the skills of the visual approach. Run it with the local launcher
# (`ad up`, no Docker needed) or with `docker compose up` where a Docker engine exists. An installed
# package carries this file and compose.secure.yaml: `ad init DIR` writes them into DIR.
#
#   AD_ROUTER_PORT  the router's port on this host (default 7447)
#   AD_ROBOT        the robot namespace, so several robots share one zenoh network (default b21)
#   AD_SIM_MODE     realtime | fast | lockstep (default realtime)

x-ad: &ad
  image: ad_arch:latest
  build: .
  network_mode: host
  restart: on-failure:3

x-zenoh-env: &zenoh-env
  AD_ZENOH_MODE: client
  AD_ZENOH_CONNECT: tcp/127.0.0.1:${AD_ROUTER_PORT:-7447}
  AD_ROBOT: ${AD_ROBOT:-b21}
  MUJOCO_GL: egl

x-needs-router: &needs-router
  router:
    condition: service_healthy

services:
  router:
    <<: *ad
    command: ad router --listen tcp/127.0.0.1:${AD_ROUTER_PORT:-7447}
    environment: *zenoh-env
    # Probed every second while starting (and after each restart), then every 10 s: every
    # probe is a process, and they would otherwise compete with the simulator for the CPU.
    healthcheck:
      test: ["CMD", "ad", "ping"]
      start_period: 120s
      start_interval: 1s
      interval: 10s
      timeout: 5s
      retries: 3

  # Its records live in the named volume `memory`, which `docker compose down` keeps (so does
  # `ad down`: the local launcher keeps the volume as the directory .ad/<project>/volumes/memory
  # beside this file, or $AD_STATE_DIR/<project>/volumes/memory).
  memory:
    <<: *ad
    command: ad memory --dir /var/lib/ad_arch/memory
    volumes:
      - memory:/var/lib/ad_arch/memory
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck: &alive-check
      test: ["CMD", "ad", "alive", "memory"]
      start_period: 120s
      start_interval: 1s
      interval: 10s
      timeout: 5s
      retries: 3

  sim:
    <<: *ad
    command: ad sim --world visual_target --start approach --mode ${AD_SIM_MODE:-realtime}
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "sim"]

  object_center:
    <<: *ad
    command: ad run object_center
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/object_center"]

  watch:
    <<: *ad
    command: ad run watch
    environment: *zenoh-env
    depends_on:
      <<: *needs-router
      memory:
        condition: service_healthy
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/watch"]

  orientation:
    <<: *ad
    command: ad run orientation
    environment: *zenoh-env
    depends_on:
      <<: *needs-router
      memory:
        condition: service_healthy
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/orientation"]

  approach:
    <<: *ad
    command: ad run approach
    environment: *zenoh-env
    depends_on:
      sim:
        condition: service_healthy
      object_center:
        condition: service_healthy
      watch:
        condition: service_healthy
      orientation:
        condition: service_healthy
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/approach"]

  # The protocol demo, without a robot: `ad up ticker tally` (or --profile demo).
  ticker:
    <<: *ad
    profiles: [demo]
    command: ad run ticker
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/ticker"]

  tally:
    <<: *ad
    profiles: [demo]
    command: ad run tally
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck:
      <<: *alive-check
      test: ["CMD", "ad", "alive", "skills/tally"]

  # The live web view (`ad web`), off by default: it serves a page over HTTP, so it runs only when
  # asked for, with `ad up --profile web` (or `docker compose --profile web up`). Loopback only
  # unless AD_WEB_LISTEN says otherwise; the healthcheck asks the server's /healthz.
  web:
    <<: *ad
    profiles: [web]
    command: ad web --listen ${AD_WEB_LISTEN:-127.0.0.1:8080}
    environment: *zenoh-env
    depends_on: *needs-router
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://${AD_WEB_LISTEN:-127.0.0.1:8080}/healthz', timeout=2)"]

volumes:
  memory:
