"""What both benchmarks record of the machine and of the tools (imported by
``accuracy.py`` and ``speed.py``, which run as scripts from this folder)."""
import os
import platform
import shutil
import subprocess
from pathlib import Path


def first_line(cmd):
    """The first line a command prints, or "not available"."""
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
        return ((p.stdout or "") + (p.stderr or "")).strip().splitlines()[0]
    except (OSError, IndexError, subprocess.SubprocessError):
        return "not available"


def machine():
    """Cores, CPU model, RAM, load average and system of this machine."""
    try:
        with open("/proc/cpuinfo") as f:
            model = next(ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor() or "unknown CPU"
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return dict(cores=os.cpu_count(), cpu=model, ram_gib=round(ram, 1), load_average=load,
                system=f"{platform.system()} {platform.release()} {platform.machine()}")


def versions():
    """contourdtm (with its git commit), GDAL, GRASS, Python and the array libraries."""
    import numpy as np
    import scipy
    import shapely

    import contourdtm
    root = Path(__file__).resolve().parents[1]
    sha = first_line(["git", "-C", str(root), "rev-parse", "--short", "HEAD"])
    dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "src"], capture_output=True,
                           text=True, check=False).stdout.strip()
    return dict(contourdtm=f"{contourdtm.__version__} (git {sha}{', src/ modified' if dirty else ''})",
                gdal=first_line(["gdalinfo", "--version"]),
                grass=first_line(["grass", "--version"]) if shutil.which("grass") else "not installed",
                python=platform.python_version(), numpy=np.__version__, scipy=scipy.__version__,
                shapely=shapely.__version__)
