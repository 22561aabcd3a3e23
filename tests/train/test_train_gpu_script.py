"""scripts/train_gpu.sh, the one prepared GPU training call, run on the CPU at a tiny size (CI has no GPU)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from easnet_search import EASNet

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_gpu_recipe_runs_both_phases_and_brings_back_a_loadable_supernet(tmp_path: Path) -> None:
    out, work = tmp_path / "out", tmp_path / "work"
    env = dict(
        os.environ,
        DEVICE="cpu",
        LARGE_STEPS="1",
        SHRINK_STEPS="1",
        CROP="48x96",
        SCENE="96x192",
        DISP="24",
        BATCH="1",
        WORKERS="0",
        OUT=str(out),
        WORK=str(work),
        PYTHON=sys.executable,
    )
    proc = subprocess.run(
        ["bash", str(ROOT / "scripts" / "train_gpu.sh")], env=env, capture_output=True, text=True, timeout=580
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    net = EASNet.load(out / "supernet_fp16.safetensors")
    assert sum(p.numel() for p in net.parameters()) > 0
    large = [json.loads(line) for line in (out / "large_metrics.jsonl").read_text().splitlines()]
    shrink = [json.loads(line) for line in (out / "shrink_metrics.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in large] == ["large"] and [r["stage"] for r in shrink] == ["scale"]
    # the shrink phase distils: its logged term is measured, not absent
    assert shrink[0]["distill"] is not None and shrink[0]["distill"] > 0
    # phase 2 started from phase 1's weights, and the result is the shrink phase's
    assert (work / "shrink" / "supernet.safetensors").is_file()
