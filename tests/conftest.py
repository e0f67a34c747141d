"""Shared test fixtures."""

import os
import tempfile

import pytest
import torch

_CACHE_ENV = "GVFRL_CACHE_DIR"
_saved_cache_env: dict = {}


def pytest_configure(config):
    """Tests keep the on-disk texture cache (gvfrl.sim.worlds) in the system's temporary
    folder, never in the user's ~/.cache: one folder per user, kept between sessions (an
    entry is keyed by everything that builds it, so a stale one is never read; the cache's
    own tests use fresh folders). Child processes inherit it."""
    _saved_cache_env["old"] = os.environ.get(_CACHE_ENV)
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    os.environ[_CACHE_ENV] = os.path.join(tempfile.gettempdir(), f"gvfrl-test-cache-{uid}")
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # `make test` runs one pytest-xdist worker per core: one intra-op torch thread each
        # (two workers with two threads each on two cores stall in OpenMP barriers)
        torch.set_num_threads(1)


def pytest_unconfigure(config):
    if "old" in _saved_cache_env:
        old = _saved_cache_env.pop("old")
        if old is None:
            os.environ.pop(_CACHE_ENV, None)
        else:
            os.environ[_CACHE_ENV] = old


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op torch thread for a module of tiny-tensor tests: on a shared 2-core CPU,
    OpenMP barrier stalls make two threads far slower. Restores the previous count."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
