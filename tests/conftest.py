"""One ti.init per test process (CPU), shared by every test; kernels compile once and are reused."""

import pytest

from taichi_pbf import runtime


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    runtime.init("cpu")
