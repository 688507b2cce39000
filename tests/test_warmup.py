"""setup.py's build step: numba's caches of the demo's kernels built into the wheel (contourdtm._warmup)."""
import importlib.util
import os
import pickle
import subprocess
import sys
import tomllib

from contourdtm._warmup import check_indexes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _setup_module():
    spec = importlib.util.spec_from_file_location("contourdtm_setup", os.path.join(ROOT, "setup.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # setup() itself runs only as __main__
    return mod


def test_build_requires_the_runtime_dependencies():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        cfg = tomllib.load(f)
    assert set(cfg["project"]["dependencies"]) <= set(cfg["build-system"]["requires"])


KERNEL = '''
import numba

@numba.njit(cache=True)
def twice(x):
    return 2 * x
'''


def test_check_indexes_keeps_content_stamped_caches(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "kern.py").write_text(KERNEL)
    env = dict(os.environ, PYTHONPATH=str(tmp_path), PYTHONDONTWRITEBYTECODE="1")
    env.pop("NUMBA_CACHE_DIR", None)
    subprocess.run([sys.executable, "-c", "from pkg.kern import twice; assert twice(2) == 4"], env=env,
                   check=True, cwd=tmp_path)
    kept = check_indexes(str(pkg))
    assert len(kept) == 1 and kept[0].endswith(".nbi")
    # an index stamped (mtime, size), as older numba's: stale after pip writes the file, so removed
    index = kept[0]
    with open(index, "rb") as f:
        version = pickle.load(f)
        _, overloads = pickle.loads(f.read())
    with open(index, "wb") as f:
        pickle.dump(version, f)
        f.write(pickle.dumps(((1.0, 2), overloads)))
    assert check_indexes(str(pkg)) == []
    assert not [n for n in os.listdir(os.path.dirname(index)) if n.endswith((".nbi", ".nbc"))]


def test_a_failed_warm_up_leaves_no_caches_and_warns(tmp_path, capsys):
    lib = tmp_path / "lib"
    (lib / "contourdtm" / "__pycache__").mkdir(parents=True)
    (lib / "contourdtm" / "__init__.py").write_text("raise ImportError('broken on purpose')\n")
    stale = lib / "contourdtm" / "__pycache__" / "x.f-1.py311.nbi"
    stale.write_bytes(b"")
    assert _setup_module().warm_up(str(lib)) is False
    assert not stale.exists()
    assert "WARNING: contourdtm: numba's caches were not built" in capsys.readouterr().err
