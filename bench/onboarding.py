"""Whether a family's latencies hold on this machine, the way a user meets them: answers for budgets across the
family, each exported as ``easnet-search --export-openvino`` writes it, compiled with OpenVINO's default
options and timed (3 warm-ups, then ``--runs`` rounds alternating over the answers, median per answer).

    python bench/onboarding.py budgets --device cpu-xeon-2c-openvino-bf16 --json bench/results/onboarding/xeon_tables_on_epyc.json
    EASNET_TABLES_DIR=/tmp/ob python bench/onboarding.py budgets --json bench/results/onboarding/onboarded_on_epyc.json
    python bench/onboarding.py stability --arch S --runs 20 --json bench/results/onboarding/stability_epyc.json

``stability``: one compiled sub-network run ``--runs`` times in a row after 3 warm-ups, per resolution.
``budgets``: ``--budgets`` budgets geometric between 1.05x the family's fastest answer and ``--top`` x its
fastest (capped at its slowest) for a ``--resolution`` camera (default 540x960); the default ``--device`` is
what ``easnet-search`` picks here. ``--record`` adds the measured / predicted ratios to
``latency_tables/validation/cross_machine.json`` (what ``easnet-search`` warns with on other machines).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import harness
import numpy as np


def _compiled(xml: Path, resolution: tuple[int, int]) -> Any:
    """A call of ``xml`` compiled with OpenVINO's default options, as a user runs the exported file."""
    from easnet_search.latency.onboard_export import compiled_call

    return compiled_call(xml, resolution)


def _time_ir(xml: Path, resolution: tuple[int, int], runs: int) -> list[float]:
    run = _compiled(xml, resolution)
    for _ in range(3):
        run()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        run()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def budgets(args: argparse.Namespace) -> dict[str, Any]:
    """The answers for ``--budgets`` budgets, measured as exported files: all compiled first, then timed in
    ``--runs`` alternating rounds (3 warm-ups each), so a slow spell of the machine weighs on every answer alike."""
    from easnet_search import EASNet
    from easnet_search.artifacts import table_ir_variant, write_ir
    from easnet_search.latency import TableCatalog, machine
    from easnet_search.search.find import choose_subnet
    from easnet_search.stereo import format_resolution, parse_resolution

    camera = parse_resolution(args.resolution)
    family = TableCatalog().resolve_family(args.device, camera)
    lo = family.fastest_ms() * 1.05
    hi = min(lo * args.top, max(e.slowest_ms + family.resize_ms(e) for e in family.entries))
    net = EASNet.from_pretrained()
    answers, runs = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, budget in enumerate(np.geomspace(lo, hi, args.budgets)):
            choice, _ = choose_subnet(family, float(budget))
            table = next(e.table for e in family.entries if e.name == choice.table_name)
            sub = net.extract(choice.arch, recalibrate=None).eval()
            sub = sub.running_at(choice.run if choice.run != choice.resolution else None)
            xml = Path(tmp) / f"sub{i}.xml"
            write_ir(sub, choice.resolution, xml, table_ir_variant(table.meta) or "float32:deformconv")
            runs[str(i)] = _compiled(xml, choice.resolution)
            answers.append((float(budget), choice))
        seconds = harness.alternate(runs, rounds=args.runs, warmup=3)
    rows = []
    for i, (budget, choice) in enumerate(answers):
        times = [1e3 * t for t in seconds[str(i)]]
        measured = statistics.median(times)
        rows.append(
            {
                "budget_ms": budget,
                "table": choice.table_name,
                "run_resolution": format_resolution(choice.run),
                "arch": choice.arch.to_json(),
                "latency_source": choice.latency_source,
                "predicted_ms": choice.predicted_latency_ms,
                "measured_ms": measured,
                "ratio": measured / choice.predicted_latency_ms,
                "spread_pct": 100 * (max(times) - min(times)) / measured,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    ratios = [r["ratio"] for r in rows]
    within = sum(abs(r - 1) <= 0.10 for r in ratios)
    top = family.top.table
    return {
        "family": family.name,
        "camera": format_resolution(camera),
        "profiled_on": machine.key_of(top.meta).to_json() if machine.key_of(top.meta) else None,
        "timed_on": {k: v for k, v in machine.this_machine("openvino").to_json().items() if k not in ("backend",)},
        "within_10pct": f"{within} of {len(rows)}",
        "ratio_range": [min(ratios), max(ratios)],
        "ratio_median": statistics.median(ratios),
        "runs": args.runs,
        "timing": "every answer compiled first, then --runs alternating rounds after 3 warm-ups; median per answer",
        "rows": rows,
    }


def stability(args: argparse.Namespace) -> dict[str, Any]:
    """Consecutive runs of one compiled sub-network per resolution: how much this machine moves by itself."""
    from easnet_search import Arch, EASNet
    from easnet_search.artifacts import write_ir
    from easnet_search.stereo import format_resolution, parse_resolution

    net = EASNet.from_pretrained()
    out = {}
    for text in args.resolution:
        res = parse_resolution(text)
        sub = net.extract(Arch.parse(args.arch), recalibrate=None).eval()
        with tempfile.TemporaryDirectory() as tmp:
            xml = Path(tmp) / "sub.xml"
            write_ir(sub, res, xml)
            times = _time_ir(xml, res, args.runs)
        out[format_resolution(res)] = {
            "runs_ms": [round(t, 1) for t in times],
            "median_ms": statistics.median(times),
            "max_over_min": max(times) / min(times),
        }
        print(text, out[format_resolution(res)], flush=True)
    return {"arch": args.arch, "warmup": 3, "results": out}


def record(result: dict[str, Any], path: Path) -> None:
    """Add ``result``'s ratios to the cross-machine record (replacing one of the same family and machines)."""
    from easnet_search.io import atomic_write_bytes

    doc = json.loads(path.read_text()) if path.exists() else {"observations": []}
    timed = {k: result["timed_on"][k] for k in ("vendor", "model", "features", "cores")}
    profiled = {k: result["profiled_on"][k] for k in ("vendor", "model", "features", "cores")}
    new = {
        "family": result["family"],
        "profiled_on": profiled,
        "timed_on": timed,
        "ratios": [round(r["ratio"], 3) for r in result["rows"]],
        "date": time.strftime("%Y-%m-%d"),
        "command": "python bench/onboarding.py budgets --record",
    }
    doc["observations"] = [
        o for o in doc["observations"] if (o["family"], o["timed_on"]) != (new["family"], new["timed_on"])
    ] + [new]
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(doc, indent=1) + "\n").encode())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    b = sub.add_parser("budgets")
    b.add_argument("--device", default=None)
    b.add_argument("--resolution", default="540x960")
    b.add_argument("--budgets", type=int, default=8)
    b.add_argument("--top", type=float, default=6.0, help="the largest budget as a multiple of the fastest")
    b.add_argument("--runs", type=int, default=10)
    b.add_argument("--record", action="store_true")
    b.add_argument("--json", default=None)
    st = sub.add_parser("stability")
    st.add_argument("--arch", default="S")
    st.add_argument("--resolution", action="append", default=None)
    st.add_argument("--runs", type=int, default=20)
    st.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.mode == "stability":
        args.resolution = args.resolution or ["270x480", "540x960"]
        result = stability(args)
        if args.json:
            harness.write_report(args.json, result)
        return
    result = budgets(args)
    if args.record:
        from easnet_search.latency.machine import cross_machine_path

        record(result, cross_machine_path())
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}))
    if args.json:
        harness.write_report(args.json, result)


if __name__ == "__main__":
    main()
