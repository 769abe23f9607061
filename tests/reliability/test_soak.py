"""The soak benchmark (benchmarks/bench_soak.py) shortened to one sim hour at 40x (~100 s).

Random bridge deaths, silences and stalls, 2 % of messages dropped each way and 10 % delayed
200 ms: no crash, daemon RSS growth < 20 % after warm-up, no overdue alert outside the
injected outages, complete MCAP files after a clean stop. Without arrival from the pose
stream (``patrol.arrival_from_pose``) a dropped "reached" status costs a re-send round trip
and the loop misses its deadline; the full 24 h runs write benchmarks/results/soak.md.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from tests.helpers.maps import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "bench_soak", ROOT / "benchmarks" / "bench_soak.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while executing it
    spec.loader.exec_module(module)
    return module


def test_short_soak_with_random_faults(tmp_path: Path) -> None:
    bench = _bench()
    faults = bench.random_faults(1.0, 3, 0.02)
    assert faults.deaths and faults.silences and faults.stalls  # seed 3 injects one of each
    # RSS: the 24 h benchmark holds +10 % (+5.5 % with 7 bridge deaths: nothing grows per
    # outage). One hour is too short to tell a one-time step from growth: two runs of this
    # seed gave +1.2 % and +11.2 % (142 -> 158 MiB, a step after warm-up), so the short run
    # fails at +20 %; a leak such as issue 12's status flood (222 -> 670 MB) is far past it
    result = bench.run_soak(
        tmp_path, sim_hours=1.0, time_scale=40.0, seed=3, drop=0.02, rss_limit_percent=20.0
    )
    assert result.failures == [], bench.report(result)
    assert result.loops >= 30
    assert result.mcap_complete and result.mcap_records > 0
