"""A pytest plugin for ``bench_marks.py``: each test's CPU and wall seconds, its fixtures
included, one JSON line per test in ``$LIFTCLI_MARKCPU_DIR``, a file per process (xdist's
workers each write their own). Loaded with ``-p _markcpu`` from ``benchmarks/``; the suite
itself never loads it.

CPU is ``time.process_time`` of the test's process: its setup, call and teardown, so a module
or session fixture is charged to the first test that asks for it, as the quick loop pays it.
A process the test starts is not in it (those tests are ``subprocess``, never quick)."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Generator
from pathlib import Path

import pytest

MARKS = ("realtime", "subprocess", "slow")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(
    item: pytest.Item, nextitem: pytest.Item | None
) -> Generator[None, object, object]:
    cpu, wall = time.process_time(), time.perf_counter()
    try:
        return (yield)
    finally:
        row = {
            "id": item.nodeid,
            "marks": sorted({m.name for m in item.iter_markers()} & set(MARKS)),
            "cpu_s": time.process_time() - cpu,
            "wall_s": time.perf_counter() - wall,
        }
        out = Path(os.environ["LIFTCLI_MARKCPU_DIR"]) / f"rows-{os.getpid()}.jsonl"
        with out.open("a", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")
