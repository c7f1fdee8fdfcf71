"""The machine record of a board."""

from __future__ import annotations

import sys

import pytest

from mcabench.machine import cpu_model, steal_share


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/cpuinfo")
def test_cpu_model_from_proc_cpuinfo_is_py_cpuinfos_brand() -> None:
    cpuinfo = pytest.importorskip("cpuinfo")
    assert cpu_model() == cpuinfo.get_cpu_info()["brand_raw"]


def test_steal_share_is_the_steal_part_of_the_cpu_time_between_two_readings() -> None:
    assert steal_share((10.0, 1000.0), (16.0, 1200.0)) == 0.03
    assert steal_share(None, (1.0, 2.0)) is None
    assert steal_share((1.0, 5.0), (1.0, 5.0)) is None  # no time passed
