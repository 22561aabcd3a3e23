"""The build tracker: what a build in flight, ended or failed reports, whatever the event loop has run yet."""

from __future__ import annotations

import asyncio

from easnet_search.service.offload import BuildTracker


async def _fail() -> None:
    raise RuntimeError("half-way")


def test_a_failed_build_reads_failed_before_its_done_callback_has_run() -> None:
    async def scenario() -> list[tuple[str, str | None]]:
        tracker = BuildTracker()
        task = tracker.start("k", _fail)
        seen = []
        while not task.done():
            await asyncio.sleep(0)
            seen.append(tracker.state("k"))  # read on every turn: also the one between the end and its callback
        await asyncio.sleep(0)
        seen.append(tracker.state("k"))
        return seen

    seen = asyncio.run(scenario())
    assert ("not_built", None) not in seen
    assert seen[-1] == ("failed", "RuntimeError: half-way")


def test_a_retry_clears_the_failure_and_an_old_end_does_not_bring_it_back() -> None:
    async def scenario() -> tuple[tuple[str, str | None], tuple[str, str | None]]:
        tracker = BuildTracker()
        first = tracker.start("k", _fail)
        await asyncio.gather(first, return_exceptions=True)
        assert tracker.state("k")[0] == "failed"
        gate = asyncio.Event()

        async def ok() -> None:
            await gate.wait()

        second = tracker.start("k", ok)
        during = tracker.state("k")
        gate.set()
        await second
        await asyncio.sleep(0)
        return during, tracker.state("k")

    during, after = asyncio.run(scenario())
    assert during == ("building", None) and after == ("not_built", None)
