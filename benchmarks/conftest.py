"""The benchmarks run once as plain tests in the full suite (``--benchmark-disable``); they
are left out of the quick tier (``-m "not slow"``)."""

import pytest


def pytest_collection_modifyitems(items):
    for item in items:
        if "benchmarks" in item.path.parts:
            item.add_marker(pytest.mark.slow)
