"""Judging a training run's checkpoints: EASNet-L, M and S on the labelled real pairs and on the synthetic held-out
set every N steps, logged to ``metrics.jsonl``; ``best.safetensors`` kept when the real pairs improve and the
synthetic set is no worse than at the start.

The real pairs (``$EASNET_REAL_PAIRS`` or ``../shared/data/real-pairs``) are for measuring and choosing only, never
for training. Each pair runs at the preset's resolution (resized), its answer is resized back and scored at the
pair's own size over every ground-truth pixel (``disp.pfm``, ``inf`` = none); the means are over pairs. This is a
small loop of the trainer's own: :func:`score_real_pairs` is the one function to swap for the package's real-pair
evaluation once it lands.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from easnet_search.arch import Arch
from easnet_search.data.readers import read_image, read_pfm
from easnet_search.evaluate import VALIDATION_SETS, evaluate, predict_disparity
from easnet_search.io import atomic_write_bytes
from easnet_search.stereo import normalize_image

__all__ = ["PRESET_RUNS", "CheckpointJudge", "EvalConfig", "load_real_pairs", "score_real_pairs"]

log = logging.getLogger(__name__)
REAL_PAIRS_ENV = "EASNET_REAL_PAIRS"
#: preset -> (refinement stages, run resolution): the issue's bar
PRESET_RUNS: dict[str, tuple[int, tuple[int, int]]] = {"L": (2, (540, 960)), "M": (1, (540, 960)), "S": (0, (270, 480))}
STATE, BEST, BEST_METRICS = "eval_state.json", "best.safetensors", "best-metrics.json"


@dataclass
class EvalConfig:
    """How often and on what a run's checkpoints are judged."""

    every: int = 50  # training steps between evaluations (the first is before the first step)
    real_pairs: str | None = None  # None: $EASNET_REAL_PAIRS or ../shared/data/real-pairs
    presets: tuple[str, ...] = ("L", "M", "S")
    exclude: tuple[str, ...] = ("sceneflow",)  # pair folders starting with these are not real scenes
    synthetic: int = 16  # scenes of the synthetic held-out set
    synthetic_set: str = "synthetic"
    tolerance: float = 0.05  # px the synthetic EPE may exceed the start's for a new best
    recalibrate: int = 8  # BN recalibration batches per extracted preset (the deployment recipe's; 0: keep)
    resolution: tuple[int, int] | None = None  # None: each preset's own (PRESET_RUNS); else one for all (tests)

    def __post_init__(self) -> None:
        if self.every < 1 or self.synthetic < 0 or any(p not in PRESET_RUNS for p in self.presets) or not self.presets:
            raise ValueError(f"evaluation needs every >= 1, synthetic >= 0 and presets from {list(PRESET_RUNS)}")
        if self.synthetic_set not in VALIDATION_SETS:
            raise ValueError(f"unknown synthetic set {self.synthetic_set!r}; known: {sorted(VALIDATION_SETS)}")


def default_real_pairs_root() -> Path:
    """``$EASNET_REAL_PAIRS``, else ``shared/data/real-pairs`` beside the checkout."""
    env = os.environ.get(REAL_PAIRS_ENV)
    if env:
        return Path(env).expanduser()
    rel = Path("shared") / "data" / "real-pairs"
    candidates = [Path.cwd().resolve().parent / rel, Path(__file__).resolve().parents[2].parent / rel]
    return next((c for c in candidates if c.is_dir()), candidates[0])


def load_real_pairs(
    root: str | os.PathLike[str] | None = None, exclude: tuple[str, ...] = ()
) -> list[tuple[str, torch.Tensor, torch.Tensor, torch.Tensor]]:
    """``(name, left, right, gt)`` of every pair folder: images [3, H, W] in [0, 1], gt [H, W] with NaN = none."""
    root = Path(root) if root else default_real_pairs_root()
    folders = sorted(p for p in root.glob("*/") if (p / "disp.pfm").is_file())
    folders = [p for p in folders if not p.name.lower().startswith(tuple(e.lower() for e in exclude))]
    if not folders:
        raise FileNotFoundError(f"no labelled pairs under {root} (folders with left.png, right.png, disp.pfm)")
    out = []
    for p in folders:
        gt = read_pfm(p / "disp.pfm")
        gt = np.where(np.isfinite(gt) & (gt > 0), gt, np.nan).astype(np.float32)
        left, right = read_image(p / "left.png"), read_image(p / "right.png")
        out.append((p.name, torch.from_numpy(left), torch.from_numpy(right), torch.from_numpy(gt)))
    return out


def score_real_pairs(sub: torch.nn.Module, pairs: list, resolution: tuple[int, int]) -> dict[str, Any]:
    """Mean EPE and bad-3 (%) over ``pairs`` of ``sub`` run at ``resolution``, scored at each pair's own size."""
    per: dict[str, dict[str, float]] = {}
    sub.eval()
    for name, left, right, gt in pairs:
        pred = predict_disparity(sub, normalize_image(left[None]), normalize_image(right[None]), resolution)[0]
        valid = torch.isfinite(gt)
        err = (pred.float() - gt)[valid].abs()
        per[name] = {"epe": float(err.mean()), "bad3": 100.0 * float((err > 3).float().mean())}
    return {
        "epe": float(np.mean([v["epe"] for v in per.values()])),
        "bad3": float(np.mean([v["bad3"] for v in per.values()])),
        "pairs": per,
    }


class CheckpointJudge:
    """Evaluates the supernet every ``cfg.every`` steps, appends the result to ``metrics.jsonl`` and keeps the best.

    Its state (the start's figures, the best's, the last evaluated step) lives in ``eval_state.json`` of the run
    folder, so a resumed run judges against the same start and evaluates a step its predecessor missed.
    """

    def __init__(self, cfg: EvalConfig, out_dir: Path, metrics_file: str = "metrics.jsonl") -> None:
        self.cfg, self.out = cfg, Path(out_dir)
        self.metrics_file = self.out / metrics_file
        self.pairs = load_real_pairs(cfg.real_pairs, cfg.exclude)
        self.synthetic = [VALIDATION_SETS[cfg.synthetic_set](cfg.synthetic)[i] for i in range(cfg.synthetic)]
        path = self.out / STATE
        self.state: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
        log.info(
            "judging on %d real pairs and %d synthetic scenes every %d steps", len(self.pairs), cfg.synthetic, cfg.every
        )

    def due(self, step: int) -> bool:
        """Whether ``step`` (the run's global step) needs an evaluation: none yet, or ``every`` steps since."""
        last = self.state.get("last_step")
        return last is None or step - int(last) >= self.cfg.every

    @torch.no_grad()
    def run(self, net: Any, step: int, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Evaluate ``net`` (an ``EASNet``) now; returns the record appended to the metrics log."""
        t0 = time.perf_counter()
        was_training = net.training
        net.eval()
        record: dict[str, Any] = {"kind": "eval", "step": step, **(extra or {})}
        try:
            for name in self.cfg.presets:
                r, resolution = PRESET_RUNS[name]
                resolution = tuple(self.cfg.resolution or resolution)
                sub = net.extract(Arch.preset(name).with_refinement(r), recalibrate=self.cfg.recalibrate or None)
                real = score_real_pairs(sub, self.pairs, resolution)
                small = tuple(self.cfg.resolution) if self.cfg.resolution else None  # tests: every run small
                syn = evaluate(sub, self.synthetic, small).metrics["epe"] if self.synthetic else float("nan")
                record[name] = {"real_epe": real["epe"], "real_bad3": real["bad3"], "synthetic_epe": syn}
                record[name]["pairs"] = real["pairs"]
        finally:
            net.train(was_training)
        record["real_epe"] = float(np.mean([record[n]["real_epe"] for n in self.cfg.presets]))
        record["synthetic_epe"] = float(np.mean([record[n]["synthetic_epe"] for n in self.cfg.presets]))
        record["seconds"] = time.perf_counter() - t0
        record["time"] = time.time()
        self._judge(net, record)
        with open(self.metrics_file, "a") as f:
            f.write(json.dumps(record) + "\n")
        self.state["last_step"] = step
        atomic_write_bytes(self.out / STATE, json.dumps(self.state, indent=2).encode())
        summary = " ".join(f"{n} {record[n]['real_epe']:.2f}px/{record[n]['real_bad3']:.1f}%" for n in self.cfg.presets)
        log.info("eval step %d: real %s; synthetic %.3f px; %s (%.0f s)", step, summary, record["synthetic_epe"],
                 "new best" if record["best"] else "not best", record["seconds"])  # fmt: skip
        return record

    def _judge(self, net: Any, record: dict[str, Any]) -> None:
        brief = {k: record[k] for k in ("step", "real_epe", "synthetic_epe")}
        start = self.state.setdefault("start", brief)
        best = self.state.get("best", start)
        record["best"] = (
            record["step"] > start["step"]
            and record["real_epe"] < best["real_epe"]
            and record["synthetic_epe"] <= start["synthetic_epe"] + self.cfg.tolerance
        )
        if record["best"]:
            net.save(self.out / BEST)
            payload = {k: v for k, v in record.items() if k != "best"}
            atomic_write_bytes(self.out / BEST_METRICS, json.dumps(payload, indent=2).encode())
            self.state["best"] = brief
