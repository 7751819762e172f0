"""dora ping node: round trips of a small payload then an image-sized one; writes the timings."""

import json
import os
import time

import numpy as np
import pyarrow as pa
from dora import Node

N = int(os.environ.get("BENCH_N", "1000"))
WARMUP = 200
SIZES = {"small": 211, "image": 320 * 240 * 3}
payloads = {k: pa.array(np.random.default_rng(0).integers(0, 255, n, dtype=np.uint8)) for k, n in SIZES.items()}
plan = [(k, WARMUP + (N if k == "small" else N // 4)) for k in SIZES]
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
        if count > WARMUP:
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
