"""The soak benchmark (benchmarks/bench_soak.py) shortened to one sim hour at 60x (~1 min).

Random bridge deaths, silences and stalls, 2 % drops and 10 % delays: no crash, daemon RSS
growth < 10 % after warm-up, no overdue alert outside the injected outages, complete MCAP
files after a clean stop. The full 24 h run writes benchmarks/results/soak.md.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

from tests.conftest import ROOT

pytestmark = [pytest.mark.slow, pytest.mark.integration]


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "bench_soak", ROOT / "benchmarks" / "bench_soak.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_short_soak_with_random_faults(tmp_path: Path) -> None:
    bench = _bench()
    faults = bench.random_faults(1.0, 3)
    assert faults.deaths or faults.silences or faults.stalls  # the seed injects something
    result = bench.run_soak(tmp_path, sim_hours=1.0, time_scale=60.0, seed=3)
    assert result.failures == [], bench.report(result)
    assert result.loops >= 30
    assert result.mcap_complete and result.mcap_records > 0
