"""The command line's allocator and garbage-collector settings (contourdtm._memory)."""
from __future__ import annotations

import ctypes
import os
import subprocess
import sys

import pytest
from click.testing import CliRunner

import contourdtm.cli.main as cli_main
from contourdtm._memory import GC_THRESHOLDS, keep_freed_memory

glibc = sys.platform.startswith("linux") and hasattr(ctypes.CDLL(None), "gnu_get_libc_version")


@pytest.mark.skipif(not glibc, reason="glibc's mallopt only")
def test_glibc_is_told():
    # a fresh interpreter: the setting is the whole process's
    out = subprocess.run([sys.executable, "-c", "from contourdtm._memory import keep_freed_memory as k; print(k())"],
                         capture_output=True, text=True, check=True,
                         env={k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")})
    assert out.stdout.strip() == "True"


@pytest.mark.parametrize("name", ["MALLOC_MMAP_MAX_", "MALLOC_TRIM_THRESHOLD_"])
def test_the_users_own_setting_stands(monkeypatch, name):
    monkeypatch.setenv(name, "0")
    assert keep_freed_memory() is False


def test_not_off_linux(monkeypatch):
    monkeypatch.setattr(sys, "platform", "darwin")
    assert keep_freed_memory() is False


def test_the_cli_asks_for_it(monkeypatch):
    calls = []
    monkeypatch.setattr(cli_main, "keep_freed_memory", lambda: calls.append("malloc") or True)
    monkeypatch.setattr(cli_main, "fewer_gc_passes", lambda: calls.append("gc"))
    monkeypatch.setattr(cli_main, "no_collection_at_exit", lambda: calls.append("exit"))
    res = CliRunner().invoke(cli_main.cli, ["check", "/nonexistent/contours.gpkg"])
    assert res.exit_code == 2 and calls == ["malloc", "gc", "exit"]


def test_the_cli_freezes_the_collector_at_exit_once():
    """The command line registers gc.freeze to run at exit, once however often it runs in one process,
    and before the handlers registered earlier (one of which sees the objects frozen)."""
    code = ("import atexit, gc; real = gc.freeze; calls = []; "
            "gc.freeze = lambda: (calls.append(1), real(), print('freeze', len(calls))); "
            "atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0)); "
            "from contourdtm.cli.main import cli; from click.testing import CliRunner; "
            "[CliRunner().invoke(cli, ['check', '/nonexistent/c.gpkg']) for _ in range(3)]; "
            "print('before', gc.get_freeze_count() == 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["before", "True", "freeze", "1", "frozen", "True"]


def test_the_cli_raises_the_collectors_thresholds():
    # a fresh interpreter: the thresholds are the whole process's, and the library leaves them alone
    code = ("import gc, contourdtm; d = gc.get_threshold(); from contourdtm.cli.main import cli; "
            "from click.testing import CliRunner; CliRunner().invoke(cli, ['check', '/nonexistent/c.gpkg']); "
            "print(d, gc.get_threshold())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    bare = subprocess.run([sys.executable, "-c", "import gc; print(gc.get_threshold())"], capture_output=True,
                          text=True, check=True)
    assert out.stdout.strip() == f"{bare.stdout.strip()} {GC_THRESHOLDS}"
