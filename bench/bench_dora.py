"""The dora hop of bench_hop.py: two dora Python nodes ping-ponging, run with `dora run`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent / "dora"


def run_dora_hop(n: int) -> dict[str, list[float]] | None:
    """Round-trip times in seconds, by message kind, or None when dora is not installed."""
    dora = shutil.which("dora") or str(Path(sys.executable).with_name("dora"))
    if not Path(dora).exists():
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "dora.json"
        env = {**os.environ, "BENCH_OUT": str(out), "BENCH_N": str(n),
               "PATH": f"{Path(sys.executable).parent}:{os.environ.get('PATH', '')}"}
        subprocess.run([dora, "run", str(HERE / "dataflow.yml")], cwd=HERE, env=env, timeout=600,
                       capture_output=True, check=False)
        if not out.exists():
            return None
        results: dict[str, list[float]] = json.loads(out.read_text())
    return {kind: samples for kind, samples in results.items() if samples}
