"""`mecano kernels`: whether the compiled time step can run, and compiling its kernels."""

from __future__ import annotations

import pytest

from mecano_py.solvers import compiled


def test_kernels_reports_availability(mecano, monkeypatch):
    result = mecano("kernels")
    assert result.exit_code == 0, result.stderr
    if compiled.numba_missing() is not None:
        assert "unavailable" in result.stdout and "fast" in result.stdout
    else:
        assert "compiled step: available" in result.stdout


def test_kernels_compile_fills_the_cache_auto_reads(mecano):
    pytest.importorskip("numba")
    result = mecano("kernels", "--compile")
    assert result.exit_code == 0, result.stderr
    assert "done in" in result.stdout and "kernels compiled" in result.stdout
    assert compiled.cache_warm()


def test_kernels_compile_without_numba_exits_2(mecano, monkeypatch):
    monkeypatch.setattr(compiled, "numba_missing", lambda: "numba is not installed (test)")
    result = mecano("kernels", "--compile")
    assert result.exit_code == 2
    assert "unavailable: numba is not installed (test)" in result.stdout
