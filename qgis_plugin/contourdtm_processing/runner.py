"""Running the ``contourdtm`` command from QGIS: no QGIS import here.

QGIS's own Python usually cannot import contourdtm (its numba, scipy,
rasterio... live in another environment, for another Python), so the
algorithms run the command as a subprocess and read what it writes:
``progress: LABEL K/N [ITEM]`` lines (``CONTOURDTM_PROGRESS=lines``, see
``contourdtm.cli.build.ProgressLines``), ``INFO:``/``WARNING:`` log lines
(``-v``), one ``Error: ...`` line for bad input (exit status 2).
"""
from __future__ import annotations

import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import threading
import time

#: The environment variable naming the command (a path, or a command line such as ``/venv/bin/python -m contourdtm``).
ENV_VAR = "CONTOURDTM_EXECUTABLE"

#: Variables that QGIS sets for its own Python, GDAL and PROJ (OSGeo4W and the macOS bundle do); in the
#: command's environment they would point its Python and its wheels' GDAL and PROJ at QGIS's files.
QGIS_ONLY_VARS = ("PYTHONHOME", "PYTHONPATH", "GDAL_DATA", "GDAL_DRIVER_PATH", "PROJ_LIB", "PROJ_DATA")

PROGRESS = re.compile(r"^progress: (\w+) (\d+)/(\d+)(?: (.*))?$")

#: Seconds between the interrupt (SIGTERM: the command removes its temporary files) and a kill, on cancel.
GRACE = 10.0


class CommandError(Exception):
    """The command failed: ``str()`` is its ``Error: ...`` line, or the last lines it wrote."""


def find_command(setting: str | None = None, environ=os.environ) -> list[str] | None:
    """The command line that runs contourdtm: the provider's setting if set,
    else ``$CONTOURDTM_EXECUTABLE``, else ``contourdtm`` on PATH; None if
    none is set or found.

    A value that is an existing file is the executable itself (a Windows
    path with spaces needs no quotes); any other is split like a shell
    command line (``/venv/bin/python -m contourdtm``).
    """
    for value in (setting, environ.get(ENV_VAR)):
        value = (value or "").strip()
        if value:
            return [value] if os.path.isfile(value) else shlex.split(value, posix=os.name != "nt")
    found = shutil.which("contourdtm", path=environ.get("PATH"))
    return [found] if found else None


def command_env(environ=os.environ) -> dict:
    """The command's environment: this one less QGIS's own Python, GDAL and
    PROJ variables, with line progress and unbuffered output."""
    env = {k: v for k, v in environ.items() if k not in QGIS_ONLY_VARS}
    env.update(CONTOURDTM_PROGRESS="lines", PYTHONUNBUFFERED="1")
    return env


def parse_progress(line: str):
    """``"progress: gridding 3/4"`` -> ``("gridding", 3, 4, None)``; None for other lines."""
    m = PROGRESS.match(line)
    return (m.group(1), int(m.group(2)), int(m.group(3)), m.group(4)) if m else None


def run(argv, *, on_line, is_canceled, ok_status=(0,), environ=os.environ):
    """Run ``argv``, calling ``on_line(line)`` for every line of its stdout
    and stderr (merged, in order) in this thread, and checking
    ``is_canceled()`` at least every 0.2 s: then the command is interrupted
    (its whole process group, so its worker processes too), and killed if
    still running after :data:`GRACE` seconds. The interrupt is SIGTERM on
    POSIX, which the command handles as Ctrl-C (it leaves through its
    cleanup, removing its temporary files): not SIGINT, which a process
    started from a background shell or ``nohup`` inherits ignored (the
    command, and Python, then keep ignoring it); CTRL_BREAK_EVENT on Windows.

    Returns the exit status (one of ``ok_status``), or None when canceled.
    Raises :class:`CommandError` for any other status, with the command's
    ``Error:`` line (the last one) or, without one, its last lines.
    """
    posix = os.name == "posix"
    lines = queue.Queue()
    tail, error, canceled_at, killed = [], None, None, False
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                          env=command_env(environ), text=True, encoding="utf-8", errors="replace", bufsize=1,
                          start_new_session=posix,
                          creationflags=0 if posix else subprocess.CREATE_NEW_PROCESS_GROUP) as proc:

        def pump():
            for ln in proc.stdout:
                lines.put(ln.rstrip("\r\n"))
            lines.put(None)

        threading.Thread(target=pump, daemon=True).start()
        while True:
            if canceled_at is None and is_canceled():
                canceled_at = time.monotonic()
                _signal(proc, signal.SIGTERM if posix else signal.CTRL_BREAK_EVENT)
            elif canceled_at is not None and not killed and time.monotonic() - canceled_at > GRACE:
                killed = True  # the group: a worker left behind would keep the pipe open
                _signal(proc, signal.SIGKILL if posix else signal.SIGTERM)
            try:
                ln = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if ln is None:
                break
            if ln.startswith("Error: "):
                error = ln
            tail = (tail + [ln])[-5:]
            on_line(ln)
        status = proc.wait()
    if canceled_at is not None:
        return None
    if status not in ok_status:
        raise CommandError(error or f"contourdtm exited with status {status}: " + " | ".join(tail))
    return status


def _signal(proc, sig):
    try:
        if os.name == "posix":
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
    except (ProcessLookupError, PermissionError):
        pass
