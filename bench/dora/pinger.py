"""dora ping node: round trips of a small payload, then 320x240 and 1920x1080 RGB image-sized ones;
writes the timings."""

import json
import os
import time

import numpy as np
import pyarrow as pa
from dora import Node

N = int(os.environ.get("BENCH_N", "1000"))
SIZES = {"small": 211, "image": 320 * 240 * 3, "hd": 1920 * 1080 * 3}
ROUNDS = {"small": N, "image": N // 4, "hd": max(20, N // 40)}  # as bench_hop.py
WARMUPS = {"small": 200, "image": 200, "hd": 10}
payloads = {k: pa.array(np.random.default_rng(0).integers(0, 255, n, dtype=np.uint8)) for k, n in SIZES.items()}
plan = [(k, WARMUPS[k] + ROUNDS[k]) for k in SIZES]
results: dict[str, list[float]] = {k: [] for k in SIZES}

node = Node()
stage, sent_at, count, started = 0, 0.0, 0, False
for event in node:
    if event["type"] == "STOP":
        break
    if event["type"] != "INPUT":
        continue
    if event["id"] == "start" and not started:
        started = True
    elif event["id"] == "pong":
        kind, total = plan[stage]
        count += 1
        if count > WARMUPS[kind]:
            results[kind].append(time.perf_counter() - sent_at)
        if count == total:
            stage, count = stage + 1, 0
            if stage == len(plan):
                with open(os.environ["BENCH_OUT"], "w") as handle:
                    json.dump(results, handle)
                break
    else:
        continue
    sent_at = time.perf_counter()
    node.send_output("ping", payloads[plan[stage][0]])
