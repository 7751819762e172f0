# The simulator and the skill host as zenoh peers, over compose.yaml and compose.hosted.yaml
# (docs/latency.md):
#
#   ad up -f compose.yaml -f compose.hosted.yaml -f compose.hosted.peer.yaml
#
# As compose.peer.yaml does for the separate skill processes: each peer connects to the router,
# learns of the other from it (gossip), listens on a loopback port picked free by the system, and
# exchanges data with the other directly. Not with compose.secure.yaml (its access control lives
# in the router).

services:
  sim:
    command: ad sim --world visual_target --start approach --mode ${AD_SIM_MODE:-realtime} --zenoh-mode peer --listen tcp/127.0.0.1:0
  skills:
    command: ad run object_center watch orientation approach --zenoh-mode peer --listen tcp/127.0.0.1:0
