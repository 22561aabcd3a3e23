"""The bench harness (``bench/harness.py``): alternation order, medians, the atomic report writer, options."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _load_harness():  # noqa: ANN202 - a module loaded from its path: bench/ is not a package
    spec = importlib.util.spec_from_file_location("bench_harness", BENCH / "harness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


harness = _load_harness()


class FakeClock:
    """A clock that advances by the next of ``steps`` each time a call is timed (two reads per call)."""

    def __init__(self, durations: list[float]) -> None:
        self.now = 0.0
        self.durations = list(durations)
        self.reads = 0

    def __call__(self) -> float:
        self.reads += 1
        if self.reads % 2 == 0:  # the second read of a call: that call took the next duration
            self.now += self.durations.pop(0)
        return self.now


def test_alternate_warms_each_variant_then_runs_every_variant_once_per_round() -> None:
    calls: list[str] = []
    variants = {name: (lambda name=name: calls.append(name)) for name in ("a", "b", "c")}
    times = harness.alternate(variants, rounds=3, warmup=2, clock=FakeClock([1.0] * 9))
    assert calls == ["a", "a", "b", "b", "c", "c"] + ["a", "b", "c"] * 3
    assert {k: len(v) for k, v in times.items()} == {"a": 3, "b": 3, "c": 3}


def test_alternate_runs_before_untimed_before_every_call() -> None:
    events: list[str] = []
    variants = {name: (lambda name=name: events.append(f"call {name}")) for name in ("x", "y")}
    harness.alternate(
        variants, rounds=1, warmup=1, before=lambda n: events.append(f"use {n}"), clock=FakeClock([0.0] * 2)
    )
    assert events == ["use x", "call x", "use y", "call y", "use x", "call x", "use y", "call y"]


def test_alternate_times_each_call_and_medians_are_per_variant() -> None:
    variants = {"fast": lambda: None, "slow": lambda: None}
    # rounds alternate fast, slow, fast, slow, fast, slow
    times = harness.alternate(variants, rounds=3, warmup=0, clock=FakeClock([1.0, 10.0, 3.0, 30.0, 2.0, 20.0]))
    assert times == {"fast": [1.0, 3.0, 2.0], "slow": [10.0, 30.0, 20.0]}
    med = harness.medians(times)
    assert med == {"fast": 2.0, "slow": 20.0}
    assert harness.ratios(med, "fast") == {"fast": 1.0, "slow": 10.0}


def test_alternate_rejects_no_rounds() -> None:
    with pytest.raises(ValueError):
        harness.alternate({"a": lambda: None}, rounds=0)


def test_write_report_records_command_machine_date_commit_and_figures(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "report.json"
    harness.write_report(path, {"ms": [1.5, 2.5]}, argv=[str(BENCH / "drift.py"), "level", "--device", "T"])
    doc = json.loads(path.read_text())
    assert doc["command"] == "python bench/drift.py level --device T"
    assert doc["figures"] == {"ms": [1.5, 2.5]}
    assert doc["machine"]["cpu"] and doc["machine"]["cores"] >= 1
    assert doc["date"][:2] == "20" and "T" in doc["date"]
    assert "commit" in doc
    assert harness.read_figures(path) == {"ms": [1.5, 2.5]}
    assert [p.name for p in path.parent.iterdir()] == ["report.json"]  # no temporary file left beside it


def test_write_report_leaves_the_previous_file_when_figures_cannot_be_written(tmp_path: Path) -> None:
    path = tmp_path / "report.json"
    harness.write_report(path, {"ok": 1}, argv=["bench/x.py"])
    before = path.read_text()
    with pytest.raises(TypeError):
        harness.write_report(path, {"bad": object()}, argv=["bench/x.py"])
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_write_report_replaces_by_rename(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    path = tmp_path / "report.json"
    renames: list[tuple[str, str]] = []
    real_replace = os.replace

    def spy(src: str, dst: str) -> None:
        renames.append((str(src), str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    harness.write_report(path, [1, 2], argv=["bench/x.py"])
    assert len(renames) == 1 and renames[0][1] == str(path) and renames[0][0] != str(path)
    assert Path(renames[0][0]).parent == tmp_path  # the temporary file sits in the same folder: a same-disk rename


def test_read_figures_of_an_old_plain_file_and_of_none(tmp_path: Path) -> None:
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"rows": {"a": 1}}))
    assert harness.read_figures(old) == {"rows": {"a": 1}}
    assert harness.read_figures(tmp_path / "missing.json") is None


def test_options_parse_presets_and_resolutions() -> None:
    assert harness.parse_presets("LMS") == ["L", "M", "S"]
    assert harness.parse_presets("s, l") == ["S", "L"]
    assert harness.parse_presets("") == []
    assert harness.parse_resolutions("270x480,540x960") == [(270, 480), (540, 960)]
    assert harness.parse_resolutions("") == []


def test_run_commands_dispatches_to_the_named_sub_command() -> None:
    seen = []
    commands = {
        "one": ("first", lambda p: p.add_argument("--n", type=int, default=1), lambda a: seen.append(("one", a.n))),
        "two": ("second", lambda p: None, lambda a: seen.append(("two",))),
    }
    harness.run_commands("test", commands, ["one", "--n", "3"])
    harness.run_commands("test", commands, ["two"])
    assert seen == [("one", 3), ("two",)]
    with pytest.raises(SystemExit):
        harness.run_commands("test", commands, [])


def test_command_line_is_relative_to_the_repository() -> None:
    assert harness.command_line([str(BENCH / "search.py"), "lookup", "--json", "a b.json"]) == (
        "python bench/search.py lookup --json 'a b.json'"
    )
