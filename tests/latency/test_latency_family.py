"""A camera's choices: resize costs per table, the family of run resolutions a device name offers a camera, and
the one search over them (``choose_subnet``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from table_fakes import fake_table_json, pin_machine

from easnet_search.arch import Arch
from easnet_search.latency import LatencyTable, ResolutionNotProfiled, TableCatalog, TableError
from easnet_search.latency.family import camera_offers
from easnet_search.latency.resize import ResizeCost, ResizeNotMeasured
from easnet_search.search.budget import NoFeasibleArch
from easnet_search.search.find import best_subnet, choose_subnet

SMALL, LARGE = (96, 192), (192, 384)


@pytest.fixture
def here(monkeypatch: pytest.MonkeyPatch) -> None:
    pin_machine(monkeypatch)


def write(folder: Path, name: str, resolution: tuple[int, int], speed: float, resize: dict | None = None) -> None:
    doc = fake_table_json(resolution, speed)
    if resize is not None:
        doc["resize"] = {"measured": resize, "validation": None}
    LatencyTable.from_json(doc, name, name=name).save(folder / f"{name}.json")


@pytest.fixture
def catalog(tmp_path: Path, here: None) -> TableCatalog:
    # the small table runs 4x faster and knows its resize cost for a LARGE camera; the large one needs none
    write(tmp_path, "dev-small-96x192", SMALL, 4.0, {"192x384": 3.0})
    write(tmp_path, "dev-small-192x384", LARGE, 1.0)
    write(tmp_path, "other-192x384", LARGE, 0.5)  # another family, faster, profiled elsewhere
    doc = fake_table_json(LARGE, 0.5)
    doc["meta"]["device_model"] = "Another CPU"
    LatencyTable.from_json(doc, "o", name="o").save(tmp_path / "other-192x384.json")
    return TableCatalog(shipped_dirs=[tmp_path])


def test_resize_cost_is_zero_at_home_measured_or_proportional_to_the_camera() -> None:
    cost = ResizeCost({"192x384": 3.0})
    assert cost.ms(SMALL, SMALL) == 0.0 and cost.ms(LARGE, SMALL) == 3.0
    assert cost.ms((384, 768), SMALL) == pytest.approx(12.0)  # 4x the pixels
    with pytest.raises(ResizeNotMeasured, match="profile-resize"):
        ResizeCost().ms(LARGE, SMALL)


@pytest.mark.parametrize(
    ("resize", "match"),
    [({"measured": {"12x": 1.0}}, "HxW"), ({"measured": {"96x192": -1}}, ">= 0"), ({"measured": []}, "object")],
)
def test_bad_resize_figures_are_a_table_error(resize: dict, match: str) -> None:
    doc = {**fake_table_json(SMALL), "resize": resize}
    with pytest.raises(TableError, match=match):
        LatencyTable.from_json(doc, "t.json")


def test_resize_figures_round_trip_and_leave_other_tables_unchanged(tmp_path: Path) -> None:
    plain = LatencyTable.from_json(fake_table_json(SMALL), "t")
    assert "resize" not in plain.to_json()
    with_resize = plain.with_resize(ResizeCost({"192x384": 3.0}, {"n": 1}))
    with_resize.save(tmp_path / "t.json")
    back = LatencyTable.load(tmp_path / "t.json")
    assert back.resize == with_resize.resize and back.resize_ms(LARGE) == 3.0 and back.resize_ms(SMALL) == 0.0
    assert back.scaled(2.0).resize_ms(LARGE) == pytest.approx(6.0)  # a machine level scales the resizes too


def test_a_family_offers_every_table_at_or_below_the_camera(catalog: TableCatalog) -> None:
    family = catalog.resolve_family("dev-small", LARGE)
    assert [e.name for e in family.entries] == ["dev-small-96x192", "dev-small-192x384"]
    assert family.camera == LARGE and [family.resize_ms(e) for e in family.entries] == [3.0, 0.0]
    # no 540x960 table: the camera defaults to the family's largest resolution
    assert catalog.resolve_family("dev-small").camera == LARGE
    # at the small camera only the small table serves
    assert [e.name for e in catalog.resolve_family("dev-small", SMALL).entries] == ["dev-small-96x192"]


def test_a_table_name_fixes_the_run_resolution_unless_another_camera_is_asked(catalog: TableCatalog) -> None:
    alone = catalog.resolve_family("dev-small-96x192")
    assert [e.name for e in alone.entries] == ["dev-small-96x192"] and alone.camera == SMALL
    sibling = catalog.resolve_family("dev-small-96x192", LARGE)
    assert [e.name for e in sibling.entries] == ["dev-small-96x192", "dev-small-192x384"]


def test_a_device_picks_the_family_profiled_here(catalog: TableCatalog) -> None:
    assert catalog.resolve_family("cpu", LARGE).name == "dev-small"  # "other" is faster but measured elsewhere


def test_a_camera_below_every_run_resolution_names_what_is_accepted(catalog: TableCatalog) -> None:
    with pytest.raises(ResolutionNotProfiled, match=r"at least 96x192"):
        catalog.resolve_family("dev-small", (48, 96))
    with pytest.raises(ResolutionNotProfiled, match="no resize cost measured"):
        catalog.resolve_family("other-192x384", (384, 768))


def test_the_listing_says_the_budgets_per_family_and_camera(catalog: TableCatalog) -> None:
    offers = {(o["family"], o["camera"]): o for o in camera_offers(catalog.entries())}
    large = offers[("dev-small", "192x384")]
    assert [r["run_resolution"] for r in large["runs"]] == ["96x192", "192x384"]
    small = catalog.get("dev-small-96x192")
    assert large["fastest_ms"] == pytest.approx(
        min(small.fastest_ms + 3.0, catalog.get("dev-small-192x384").fastest_ms)
    )


class EpeByResolution:
    """A predictor that prefers bigger sub-networks, and rates the small run resolution ``penalty`` px worse."""

    unit = "px"

    def __init__(self, penalty: float) -> None:
        self.penalty = penalty
        self.resolution: tuple[int, int] | None = None

    def at(self, resolution: tuple[int, int]) -> EpeByResolution:
        other = EpeByResolution(self.penalty)
        other.resolution = tuple(resolution)  # type: ignore[assignment]
        return other

    def predict(self, archs: list[Arch]) -> np.ndarray:
        extra = self.penalty if self.resolution == SMALL else 0.0
        return np.array([10.0 - sum(a.ks) / 16 - sum(a.e) / 16 - a.s - a.r + extra for a in archs])

    __call__ = predict


@pytest.mark.parametrize(("penalty", "run"), [(0.0, SMALL), (50.0, LARGE)])
def test_the_search_chooses_the_run_resolution_with_the_arch(catalog: TableCatalog, penalty: float, run: tuple) -> None:
    family = catalog.resolve_family("dev-small", LARGE)
    large = catalog.get("dev-small-192x384")
    budget = large.fastest_ms * 1.5
    choice, _ = choose_subnet(family, budget, EpeByResolution(penalty), refine=True)
    assert choice.resolution == LARGE and choice.run == run and choice.predicted_latency_ms <= budget
    assert choice.resize_ms == (3.0 if run == SMALL else 0.0)
    table = catalog.get("dev-small-96x192" if run == SMALL else "dev-small-192x384").table
    alone, _ = best_subnet(table, budget - choice.resize_ms, EpeByResolution(penalty), refine=True)
    assert alone.arch == choice.arch and choice.predicted_latency_ms == pytest.approx(
        alone.predicted_latency_ms + choice.resize_ms
    )
    assert choice.to_json()["run_resolution"] == f"{run[0]}x{run[1]}" and choice.to_json()["resolution"] == "192x384"


def test_a_budget_below_every_run_resolution_names_the_fastest_over_them(catalog: TableCatalog) -> None:
    family = catalog.resolve_family("dev-small", LARGE)
    with pytest.raises(NoFeasibleArch, match="for a 192x384 camera") as info:
        choose_subnet(family, family.fastest_ms() * 0.9, EpeByResolution(0.0), refine=True)
    assert info.value.fastest_ms == pytest.approx(family.fastest_ms())
