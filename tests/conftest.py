"""Shared fixtures: one headless GL context for the session, checked after every test."""

from __future__ import annotations

import pytest

from shadowproof.raster.context import get_context


@pytest.fixture(scope="session")
def ctx():
    return get_context()


@pytest.fixture(autouse=True)
def _gl_clean(request):
    """Any test that touched GL must leave no GL error behind."""
    yield
    if "ctx" in request.fixturenames:
        assert request.getfixturevalue("ctx").error == "GL_NO_ERROR"


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Never read or fill the user's reference cache from a test."""
    monkeypatch.setenv("SHADOWPROOF_CACHE", str(tmp_path_factory.mktemp("cache")))
