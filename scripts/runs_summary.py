"""The metrics history of a training run's checkpoint evaluations, as JSON and a Markdown table.

    python scripts/runs_summary.py runs/real-adapt -o bench/results/real-adapt/runs-summary

reads ``<run>/metrics.jsonl`` (the ``"kind": "eval"`` records ``easnet train --eval-every`` writes) and writes
``runs-summary.json`` and ``runs-summary.md``: step, hours, EASNet-L/M/S mean EPE and bad-3 over the real pairs,
synthetic held-out EPE, and whether the checkpoint became the run's best. OpenCV SGBM's figures on the same pairs
(``../shared/data/real-pairs/sgbm-baseline.txt``) are the bar.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: OpenCV StereoSGBM on the 12 real pairs (sgbm-baseline.txt): mean EPE and mean bad-3
SGBM = {"real_epe": 5.31, "real_bad3": 23.2}
PRESETS = ("L", "M", "S")


def rows(metrics: Path) -> list[dict[str, object]]:
    """One row per evaluation record of ``metrics`` (a metrics.jsonl)."""
    out = []
    for line in metrics.read_text().splitlines():
        rec = json.loads(line)
        if rec.get("kind") != "eval":
            continue
        row: dict[str, object] = {"step": rec["step"], "hours": round(float(rec.get("hours", 0.0)), 3)}
        for p in PRESETS:
            if p in rec:
                row[p] = {k: round(float(rec[p][k]), 3) for k in ("real_epe", "real_bad3", "synthetic_epe")}
        row["real_epe"] = round(float(rec["real_epe"]), 3)
        row["synthetic_epe"] = round(float(rec["synthetic_epe"]), 3)
        row["best"] = bool(rec.get("best"))
        out.append(row)
    return out


def markdown(table: list[dict[str, object]], run: str) -> str:
    """The rows as a Markdown table."""
    head = "| step | hours | " + " | ".join(f"{p} real EPE / bad-3" for p in PRESETS)
    head += " | L/M/S synthetic EPE | mean real EPE | best |\n"
    head += "|" + " --- |" * (5 + len(PRESETS)) + "\n"
    lines = []
    for r in table:
        cells = [str(r["step"]), f"{r['hours']:.2f}"]
        cells += [f"{r[p]['real_epe']:.2f} px / {r[p]['real_bad3']:.1f} %" if p in r else "-" for p in PRESETS]
        cells.append(" / ".join(f"{r[p]['synthetic_epe']:.2f}" for p in PRESETS if p in r))
        cells += [f"{r['real_epe']:.2f}", "yes" if r["best"] else ""]
        lines.append("| " + " | ".join(cells) + " |")
    bar = (
        f"Bar (issue 42): L <= 4.78 px and <= 23.2 % bad-3; M, S <= 5.31 px. OpenCV SGBM: {SGBM['real_epe']} px, "
        f"{SGBM['real_bad3']} % bad-3."
    )
    about = (
        "The job of `scripts/train_real.sh` (its header says what each step trains). Real EPE / bad-3: mean over the "
        "12 real pairs of ../shared/data/real-pairs (all but the FlyingThings3D one), each scored at its own size over "
        "every ground-truth pixel; L (r=2) and M (r=1) run at 540x960, S (r=0) at 270x480. Synthetic: the 16 scenes "
        "of the held-out set `synthetic` (288x576). Hours: the job's wall-clock time, its pauses by other work "
        "(`kill -STOP`) included. best: kept as best.safetensors (real mean of L/M/S improved, synthetic mean within "
        "0.05 px of the start's)."
    )
    return f"# Checkpoint evaluations of `{run}`\n\n{about}\n\n{bar}\n\n" + head + "\n".join(lines) + "\n"


def main() -> None:
    """Write the summary files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="the run folder (holding metrics.jsonl)")
    ap.add_argument("-o", "--output", type=Path, required=True, help="output path without suffix")
    args = ap.parse_args()
    table = rows(args.run / "metrics.jsonl")
    earlier = args.output.with_suffix(".json")
    if earlier.exists() and table:
        # a run resumed on another machine holds only its own evaluations: keep the history before its first
        first = min(int(r["step"]) for r in table)  # type: ignore[call-overload]
        kept = [r for r in json.loads(earlier.read_text()).get("evaluations", []) if int(r["step"]) < first]
        table = kept + table
    args.output.parent.mkdir(parents=True, exist_ok=True)
    payload = {"run": str(args.run), "sgbm": SGBM, "evaluations": table}
    args.output.with_suffix(".json").write_text(json.dumps(payload, indent=2) + "\n")
    args.output.with_suffix(".md").write_text(markdown(table, str(args.run)))
    print(f"wrote {args.output}.json and .md ({len(table)} evaluations)")


if __name__ == "__main__":
    main()
