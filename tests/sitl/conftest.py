"""SITL tier: the kernels are compiled before the first process starts (tests/conftest.py)."""

import pytest


@pytest.fixture(scope="session", autouse=True)
def _kernels_compiled_before_any_process(compiled_kernels):
    return compiled_kernels
