"""Which accuracy-dataset protocol ranks sub-networks as the real pair does (measurements, not timings).

    python bench/study_accuracy_protocol.py --out bench/results/protocol_study.json --workers 2
    python bench/study_accuracy_protocol.py --report bench/results/protocol_study.json

Measures ``--n`` sub-networks (the presets L/M/S at r = 0/1/2, then random ones spread over the OpenVINO bf16
270x480 table's latency range), each extracted with the deployment recipe, on every candidate protocol's terms:

- ``A_*``: BN recalibrated on the 8 deployment batches (the world at one scale, as shipped):
  ``A_syn<i>``: the 12 first ``synthetic-detail`` scenes at 288x576; ``A_t270_<i>``: the first 4 of them run at
  270x480; ``A_zoom<i>``: 2 scenes of the same world zoomed 1.875x (540x1080, disparities to 180 px);
  ``A_real<H>_<part>``: the real Scene Flow pair run at 270x480 and 540x960, scored at 540x960 on each part
  (``easnet_search.search.accuracy_terms.HALVES``; the shipped ``protocol_study.json`` was measured when the
  parts were the left and right halves only);
- ``B_*``: recalibrated on 4 batches of the world at scale 1 and 4 zoomed 1.875x (both training scales):
  ``B_syn<i>`` (4 scenes) and ``B_real<H>_<half>``.

The file is rewritten atomically after each sub-network, so an interrupted run resumes. ``--report`` prints each
candidate protocol's Kendall tau against the real pair's right half (never a row term there) and its cost per
row. ``bench/study_protocol_splits.py`` then compares ways of splitting the pair into a row part and a judge.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from easnet_search.io import atomic_write_bytes

N_SYN, N_T270, N_ZOOM, N_SYN_B = 12, 4, 2, 4
ZOOM = 1.875
_W: dict = {}


def study_archs(n: int, seed: int = 11) -> list[tuple[str, dict]]:
    """The presets at r = 0/1/2, then random sub-networks at evenly spaced quantiles of predicted latency."""
    from easnet_search import Arch
    from easnet_search.latency.catalog import resolve_table

    out = [(f"{p}-r{r}", Arch.preset(p).with_refinement(r).to_json()) for p in "LMS" for r in (0, 1, 2)]
    table = resolve_table("cpu-xeon-2c-openvino-bf16-270x480")
    rng = np.random.default_rng(seed)
    pool = [Arch.sample(rng).canonical() for _ in range(400)]
    pool.sort(key=table.predict)
    k = n - len(out)
    for j, i in enumerate(np.linspace(0, len(pool) - 1, k).round().astype(int)):
        out.append((f"random{j}", pool[i].to_json()))
    return out


def _init() -> None:
    import torch

    from easnet_search import EASNet
    from easnet_search.data import SceneFlowSample, SyntheticStereo
    from easnet_search.evaluate import DETAIL_PLAIN, DETAIL_THIN, DETAIL_VALIDATION_SEED, detail_validation_set

    torch.set_num_threads(1)
    val = detail_validation_set(N_SYN)
    zoom = SyntheticStereo(
        length=N_ZOOM,
        size=(round(288 * ZOOM), round(576 * ZOOM)),
        max_disp=96.0 * ZOOM,
        seed=DETAIL_VALIDATION_SEED,
        layers=(10, 28),
        thin=DETAIL_THIN,
        plain=DETAIL_PLAIN,
    )
    _W.update(
        net=EASNet.from_pretrained().eval(),
        syn=[val[i] for i in range(N_SYN)],
        zoom=[zoom[i] for i in range(N_ZOOM)],
        real=SceneFlowSample()[0],
    )


def _measure(item: tuple[str, dict]) -> tuple[str, dict]:
    from easnet_search import Arch
    from easnet_search.deploy import calibration_batches
    from easnet_search.search.accuracy_terms import real_terms, scene_terms

    name, arch_json = item
    arch = Arch.from_json(arch_json)
    net = _W["net"]
    row: dict = {"arch": arch.canonical().to_json(), "id": arch.id}
    sec: dict = {}

    def timed(key, fn):
        t0 = time.perf_counter()
        got = fn()
        sec[key] = time.perf_counter() - t0
        return got

    sub = timed("A_extract", lambda: net.extract(arch, 8).eval().fuse())
    row.update({f"A_{k}": v for k, v in timed("A_syn", lambda: scene_terms(sub, _W["syn"])).items()})
    t270 = timed("A_t270", lambda: scene_terms(sub, _W["syn"][:N_T270], (270, 480)))
    row.update({f"A_t270_{k[3:]}": v for k, v in t270.items()})
    zoom = timed("A_zoom", lambda: scene_terms(sub, _W["zoom"]))
    row.update({f"A_zoom{k[3:]}": v for k, v in zoom.items()})
    row.update({f"A_{k}": v for k, v in timed("A_real", lambda: real_terms(sub, _W["real"])).items()})

    both = list(calibration_batches(4)) + list(calibration_batches(4, seed=8, zoom=ZOOM))
    sub = timed("B_extract", lambda: net.extract(arch, both).eval().fuse())
    row.update({f"B_{k}": v for k, v in timed("B_syn", lambda: scene_terms(sub, _W["syn"][:N_SYN_B])).items()})
    row.update({f"B_{k}": v for k, v in timed("B_real", lambda: real_terms(sub, _W["real"])).items()})
    row["seconds"] = sec
    return name, row


def run(out: Path, n: int, workers: int) -> None:
    doc = json.loads(out.read_text()) if out.exists() else {"rows": {}}
    todo = [it for it in study_archs(n) if it[0] not in doc["rows"]]
    print(f"{len(doc['rows'])} measured, {len(todo)} to go", flush=True)
    with mp.get_context("spawn").Pool(workers, initializer=_init) as pool:
        for name, row in pool.imap_unordered(_measure, todo):
            doc["rows"][name] = row
            atomic_write_bytes(out, json.dumps(doc, indent=1).encode())
            print(f"{name}: real540_b {row['A_real540_b']:.3f} real270_b {row['A_real270_b']:.3f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("bench/results/protocol_study.json"))
    parser.add_argument("--n", type=int, default=28)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--report", type=Path, default=None)
    args = parser.parse_args()
    if args.report:
        from protocol_report import report  # bench/ is on sys.path when run as a script

        report(args.report)
        return
    run(args.out, args.n, args.workers)


if __name__ == "__main__":
    main()
