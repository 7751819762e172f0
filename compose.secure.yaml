# The secure profile over compose.yaml: TLS on every link with mutual certificates, user/password
# authentication, and the router's access control and size limits (see docs/security.md).
#
#   ad certs "$PWD/certs" --robot "${AD_ROBOT:-b21}"        # once: CA, certificates, per-service configs
#   export AD_CERTS_DIR="$PWD/certs"
#   ad up -f compose.yaml -f compose.secure.yaml          # local processes; or, with Docker:
#   docker compose -f compose.yaml -f compose.secure.yaml up
#   ad demo approach --secure                              # all of the above for the main job
#   AD_ZENOH_CONFIG=$AD_CERTS_DIR/config/user.json5 AD_ZENOH_CONNECT=tls/127.0.0.1:7447 ad list
#
#   AD_CERTS_DIR  absolute path of the directory made by `ad certs` (required). A service sees only
#                 the CA certificate and its own certificate, key and config, mounted read-only at
#                 the same path as on the host, so the paths written in the configs hold in both.
#                 Run `ad certs` with the same --robot as AD_ROBOT: the access rules name it.

x-tls-endpoint: &tls-endpoint tls/127.0.0.1:${AD_ROUTER_PORT:-7447}

services:
  router:
    command: ad router --listen tls/127.0.0.1:${AD_ROUTER_PORT:-7447}
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/router.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/router.pem:${AD_CERTS_DIR}/certs/router.pem:ro
      - ${AD_CERTS_DIR}/certs/router.key:${AD_CERTS_DIR}/certs/router.key:ro
      - ${AD_CERTS_DIR}/config/router.json5:${AD_CERTS_DIR}/config/router.json5:ro
      - ${AD_CERTS_DIR}/config/usrpwd.txt:${AD_CERTS_DIR}/config/usrpwd.txt:ro

  memory:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/memory.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/memory.pem:${AD_CERTS_DIR}/certs/memory.pem:ro
      - ${AD_CERTS_DIR}/certs/memory.key:${AD_CERTS_DIR}/certs/memory.key:ro
      - ${AD_CERTS_DIR}/config/memory.json5:${AD_CERTS_DIR}/config/memory.json5:ro

  sim:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/sim.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/sim.pem:${AD_CERTS_DIR}/certs/sim.pem:ro
      - ${AD_CERTS_DIR}/certs/sim.key:${AD_CERTS_DIR}/certs/sim.key:ro
      - ${AD_CERTS_DIR}/config/sim.json5:${AD_CERTS_DIR}/config/sim.json5:ro

  object_center:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/object_center.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/object_center.pem:${AD_CERTS_DIR}/certs/object_center.pem:ro
      - ${AD_CERTS_DIR}/certs/object_center.key:${AD_CERTS_DIR}/certs/object_center.key:ro
      - ${AD_CERTS_DIR}/config/object_center.json5:${AD_CERTS_DIR}/config/object_center.json5:ro

  watch:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/watch.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/watch.pem:${AD_CERTS_DIR}/certs/watch.pem:ro
      - ${AD_CERTS_DIR}/certs/watch.key:${AD_CERTS_DIR}/certs/watch.key:ro
      - ${AD_CERTS_DIR}/config/watch.json5:${AD_CERTS_DIR}/config/watch.json5:ro

  orientation:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/orientation.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/orientation.pem:${AD_CERTS_DIR}/certs/orientation.pem:ro
      - ${AD_CERTS_DIR}/certs/orientation.key:${AD_CERTS_DIR}/certs/orientation.key:ro
      - ${AD_CERTS_DIR}/config/orientation.json5:${AD_CERTS_DIR}/config/orientation.json5:ro

  approach:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/approach.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/approach.pem:${AD_CERTS_DIR}/certs/approach.pem:ro
      - ${AD_CERTS_DIR}/certs/approach.key:${AD_CERTS_DIR}/certs/approach.key:ro
      - ${AD_CERTS_DIR}/config/approach.json5:${AD_CERTS_DIR}/config/approach.json5:ro

  ticker:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/ticker.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/ticker.pem:${AD_CERTS_DIR}/certs/ticker.pem:ro
      - ${AD_CERTS_DIR}/certs/ticker.key:${AD_CERTS_DIR}/certs/ticker.key:ro
      - ${AD_CERTS_DIR}/config/ticker.json5:${AD_CERTS_DIR}/config/ticker.json5:ro

  tally:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/tally.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/tally.pem:${AD_CERTS_DIR}/certs/tally.pem:ro
      - ${AD_CERTS_DIR}/certs/tally.key:${AD_CERTS_DIR}/certs/tally.key:ro
      - ${AD_CERTS_DIR}/config/tally.json5:${AD_CERTS_DIR}/config/tally.json5:ro

  web:
    environment:
      AD_ZENOH_CONNECT: *tls-endpoint
      AD_ZENOH_CONFIG: ${AD_CERTS_DIR:?set AD_CERTS_DIR to the absolute path of the directory made by ad certs}/config/web.json5
    volumes:
      - ${AD_CERTS_DIR}/ca/ca.pem:${AD_CERTS_DIR}/ca/ca.pem:ro
      - ${AD_CERTS_DIR}/certs/web.pem:${AD_CERTS_DIR}/certs/web.pem:ro
      - ${AD_CERTS_DIR}/certs/web.key:${AD_CERTS_DIR}/certs/web.key:ro
      - ${AD_CERTS_DIR}/config/web.json5:${AD_CERTS_DIR}/config/web.json5:ro
