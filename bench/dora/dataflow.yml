# Two dora Python nodes doing the same ping-pong as bench_hop.py (run by bench_dora.py).
nodes:
  - id: pinger
    path: pinger.py
    inputs:
      pong: echo/pong
      start: dora/timer/millis/500
    outputs:
      - ping
  - id: echo
    path: echo.py
    inputs:
      ping: pinger/ping
    outputs:
      - pong
