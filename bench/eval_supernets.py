"""Supernets side by side on the same sub-networks: the real pair at two resolutions and a synthetic set (not a test).

    python bench/eval_supernets.py shipped=easnet_search/assets/supernet.safetensors \\
        plain=runs/distill/plain/supernet.safetensors distill=runs/distill/kd/supernet.safetensors \\
        --json bench/results/distill/compare.json

For EASNet-L, -M, -S and ``--n`` sampled sub-networks (``Arch.sample`` with seeds 500, 501, ..., as
``eval_population.py``), each supernet's sub-network is recalibrated on the 8 deployment batches, run on the real
Scene Flow pair at each of ``--resolutions`` (scored at 540x960), and on the first ``--pairs`` scenes of the
Scene Flow-like synthetic validation set (``synthetic-detail``, 288x576). Sub-networks are the outer loop and the
supernets alternate inside it. Resumable: rows already in ``--json`` are kept. Deterministic: single measurements
of each sub-network, not timings. The summary counts, per column, the sub-networks each candidate beats the first
supernet on.
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
from pathlib import Path

import numpy as np

from easnet_search import Arch, EASNet
from easnet_search.data import SceneFlowSample
from easnet_search.evaluate import VALIDATION_SETS, evaluate
from easnet_search.io import atomic_write_bytes
from easnet_search.stereo import format_resolution, parse_resolution

log = logging.getLogger("eval_supernets")


def _archs(n: int) -> dict[str, Arch]:
    named = {p: Arch.preset(p) for p in ("L", "M", "S")}
    named.update({f"sampled{i}": Arch.sample(np.random.default_rng(500 + i)) for i in range(n)})
    return named


def _measure(net: EASNet, arch: Arch, resolutions: list[tuple[int, int]], synthetic) -> dict[str, float]:
    sub = net.extract(arch, 8).eval()
    row: dict[str, float] = {}
    for res in resolutions:
        m = evaluate(sub, SceneFlowSample(), resolution=res).metrics
        row[f"real{format_resolution(res)}_epe"] = m["epe"]
        row[f"real{format_resolution(res)}_bad3"] = m["bad3"]
    row["synthetic_epe"] = evaluate(sub, synthetic).metrics["epe"]
    return row


def summarise(rows: dict[str, dict[str, dict[str, float]]], names: list[str]) -> dict[str, dict[str, object]]:
    """Per candidate and EPE column: how many sub-networks it beats the first supernet on, and the mean change."""
    base = names[0]
    out: dict[str, dict[str, object]] = {}
    for cand in names[1:]:
        per: dict[str, object] = {}
        cols = sorted({k for r in rows.values() for k in r.get(base, {}) if k.endswith("_epe")})
        for col in cols:
            pairs = [(r[base][col], r[cand][col]) for r in rows.values() if col in r.get(base, {}) and cand in r]
            if not pairs:
                continue
            diffs = [c - b for b, c in pairs]
            per[col] = {
                "better": sum(d < 0 for d in diffs),
                "of": len(diffs),
                "mean_change": statistics.fmean(diffs),
                "median_change": statistics.median(diffs),
            }
        out[cand] = per
    return out


def markdown(rows: dict[str, dict[str, dict[str, float]]], names: list[str]) -> str:
    """The rows as a markdown table: per sub-network, each column's EPE (bad-3 for the real pair) per supernet."""
    cols = sorted({k for r in rows.values() for v in r.values() for k in v if k.endswith("_epe")})
    head = "| sub-network | " + " | ".join(f"{c.removesuffix('_epe')}: {n}" for c in cols for n in names) + " |"
    lines = [head, "|---|" + "---|" * (len(cols) * len(names))]
    for key, r in rows.items():
        cells = []
        for c in cols:
            best = min((r[n][c] for n in names if n in r and c in r[n]), default=None)
            for n in names:
                v = r.get(n, {}).get(c)
                text = "" if v is None else f"{v:.2f}"
                cells.append(f"**{text}**" if v is not None and v == best else text)
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("supernets", nargs="+", help="NAME=PATH, the first is the baseline")
    parser.add_argument("--n", type=int, default=16, help="sampled sub-networks besides L, M, S")
    parser.add_argument("--resolutions", default="270x480,540x960")
    parser.add_argument("--pairs", type=int, default=4, help="scenes of the synthetic-detail validation set")
    parser.add_argument("--json", required=True)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    nets = {}
    for spec in args.supernets:
        name, _, path = spec.partition("=")
        if not path:
            parser.error(f"supernet {spec!r} is not NAME=PATH")
        nets[name] = EASNet.load(path)
    resolutions = [parse_resolution(r) for r in args.resolutions.split(",")]
    synthetic = [VALIDATION_SETS["synthetic-detail"](args.pairs)[i] for i in range(args.pairs)]
    out = Path(args.json)
    done = json.loads(out.read_text())["rows"] if out.is_file() else {}
    rows: dict[str, dict[str, dict[str, float]]] = done
    for key, arch in _archs(args.n).items():
        row = rows.setdefault(key, {})
        row.setdefault("arch", str(arch))  # type: ignore[arg-type]
        for name, net in nets.items():
            if name in row:
                continue
            row[name] = _measure(net, arch, resolutions, synthetic)
            log.info("%s %s %s: %s", key, arch, name, {k: round(v, 3) for k, v in row[name].items()})
            report = {"args": vars(args), "rows": rows, "summary": summarise(_only_measured(rows), list(nets))}
            atomic_write_bytes(out, json.dumps(report, indent=2).encode())
    print(markdown(_only_measured(rows), list(nets)))
    print(json.dumps(summarise(_only_measured(rows), list(nets)), indent=2))


def _only_measured(rows: dict) -> dict:
    return {k: {n: v for n, v in r.items() if isinstance(v, dict)} for k, r in rows.items()}


if __name__ == "__main__":
    main()
