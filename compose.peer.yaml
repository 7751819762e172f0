# The simulator and the approach's skills as zenoh peers, over compose.yaml (docs/latency.md):
#
#   ad up -f compose.yaml -f compose.peer.yaml          (or docker compose -f ... -f ... up)
#
# Each peer still connects to the router, which tells it of the others (gossip), and also listens
# on a loopback port of its own, picked free by the system: the peers then connect to each other
# and exchange data directly, one hop instead of two through the router. The router, memory, the
# CLI, the web view and the recorder stay clients and see everything as before. The healthchecks
# are the same `ad alive` clients.
#
# Not with compose.secure.yaml: its access control lives in the router, and a peer's own endpoint
# would take traffic past it. For the approach's skills in one host, use compose.hosted.peer.yaml
# over compose.yaml and compose.hosted.yaml instead.

services:
  sim:
    command: ad sim --world visual_target --start approach --mode ${AD_SIM_MODE:-realtime} --zenoh-mode peer --listen tcp/127.0.0.1:0
  object_center:
    command: ad run object_center --zenoh-mode peer --listen tcp/127.0.0.1:0
  watch:
    command: ad run watch --zenoh-mode peer --listen tcp/127.0.0.1:0
  orientation:
    command: ad run orientation --zenoh-mode peer --listen tcp/127.0.0.1:0
  approach:
    command: ad run approach --zenoh-mode peer --listen tcp/127.0.0.1:0
