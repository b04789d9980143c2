"""mecano_py.memory.configure_malloc: glibc tuning by MECANO_MALLOC, a no-op elsewhere, idempotent.

The tests give it a stand-in C library that records the mallopt calls, so the test process's
own allocator is never retuned; one test only checks that the real lookup finds glibc's
mallopt on a glibc Linux (and nothing elsewhere) without calling it.
"""

from __future__ import annotations

import platform
import sys

import pytest

from mecano_py import memory
from mecano_py.errors import OptionError


class FakeLibc:
    def __init__(self, result: int = 1) -> None:
        self.calls: list[tuple[int, int]] = []
        self.result = result

    def mallopt(self, param: int, value: int) -> int:
        self.calls.append((param, value))
        return self.result


@pytest.fixture
def fresh(monkeypatch):
    """A process where configure_malloc was never called, no malloc variables set."""
    monkeypatch.setattr(memory, "_done", None)
    for name in ("MECANO_MALLOC", "MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_"):
        monkeypatch.delenv(name, raising=False)
    libc = FakeLibc()
    monkeypatch.setattr(memory, "_libc", lambda: libc)
    return libc


def test_system_mode_does_nothing(fresh, monkeypatch):
    monkeypatch.setenv("MECANO_MALLOC", "system")
    assert memory.configure_malloc() == {}
    assert fresh.calls == []


def test_unset_means_the_default_mode(fresh, monkeypatch):
    unset = memory.configure_malloc()
    calls = list(fresh.calls)
    monkeypatch.setattr(memory, "_done", None)
    monkeypatch.setenv("MECANO_MALLOC", memory.DEFAULT)
    assert memory.configure_malloc() == unset
    assert fresh.calls == 2 * calls


@pytest.mark.parametrize("mode", ["balanced", "fast", "compact", " Compact "])
def test_a_mode_sets_both_thresholds_once(fresh, monkeypatch, mode):
    monkeypatch.setenv("MECANO_MALLOC", mode)
    mmap_threshold, trim_threshold = memory.SETTINGS[mode.strip().lower()]
    first = memory.configure_malloc()
    assert first == {"M_MMAP_THRESHOLD": mmap_threshold, "M_TRIM_THRESHOLD": trim_threshold}
    assert sorted(fresh.calls) == sorted([(memory.M_MMAP_THRESHOLD, mmap_threshold),
                                          (memory.M_TRIM_THRESHOLD, trim_threshold)])
    # idempotent: later calls (every api.solve) neither call mallopt again nor change the answer
    assert memory.configure_malloc() == first
    assert memory.configure_malloc() == first
    assert len(fresh.calls) == 2


def test_settings_are_what_glibc_accepts():
    # mallopt refuses an mmap threshold above HEAP_MAX_SIZE / 2 = 32 MiB (64-bit glibc) and
    # takes int arguments; the trim threshold lies above the mmap threshold, as in glibc's
    # own dynamic rule (trim = 2 x mmap)
    for mode, values in memory.SETTINGS.items():
        if values is not None:
            assert 0 < values[0] <= 32 * 1024 * 1024 < 2**31, mode
            assert values[0] < values[1] < 2**31, mode


def test_glibc_variables_of_the_user_win(fresh, monkeypatch):
    monkeypatch.setenv("MECANO_MALLOC", "compact")
    monkeypatch.setenv("MALLOC_MMAP_THRESHOLD_", "65536")
    trim = memory.SETTINGS["compact"][1]
    assert memory.configure_malloc() == {"M_TRIM_THRESHOLD": trim}
    assert fresh.calls == [(memory.M_TRIM_THRESHOLD, trim)]


def test_not_glibc_is_a_no_op(fresh, monkeypatch):
    monkeypatch.setenv("MECANO_MALLOC", "compact")
    monkeypatch.setattr(memory, "_libc", lambda: None)
    assert memory.configure_malloc() == {}
    assert memory.configure_malloc() == {}


def test_refused_setting_is_not_reported(fresh, monkeypatch):
    monkeypatch.setenv("MECANO_MALLOC", "compact")
    fresh.result = 0           # mallopt returns 0 when it refuses a value
    assert memory.configure_malloc() == {}


def test_bad_mode_names_the_variable(fresh, monkeypatch):
    monkeypatch.setenv("MECANO_MALLOC", "tiny")
    with pytest.raises(OptionError, match="MECANO_MALLOC='tiny'.*balanced, fast, compact, system"):
        memory.configure_malloc()


def test_real_lookup_finds_mallopt_only_on_glibc(monkeypatch):
    libc = memory._libc()          # looked up, never called here
    if sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc":
        assert libc is not None and callable(libc.mallopt)
    else:
        assert libc is None
