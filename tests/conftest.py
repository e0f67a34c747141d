"""Shared test fixtures."""

import os
import shutil
import tempfile

import pytest
import torch

_CACHE_ENV = "GVFRL_CACHE_DIR"
_cache_env: dict = {}


def pytest_configure(config):
    """The session's on-disk texture cache (gvfrl.sim.worlds) lives in a temporary folder,
    never in the user's ~/.cache; child processes inherit it."""
    _cache_env["old"] = os.environ.get(_CACHE_ENV)
    _cache_env["tmp"] = tempfile.mkdtemp(prefix="gvfrl-test-cache-")
    os.environ[_CACHE_ENV] = _cache_env["tmp"]


def pytest_unconfigure(config):
    if "tmp" in _cache_env:
        shutil.rmtree(_cache_env.pop("tmp"), ignore_errors=True)
        old = _cache_env.pop("old")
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
