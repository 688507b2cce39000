"""Scale-out on Dask (contourdtm.parallel): a LocalCluster of 2 worker processes gives the
single-machine file byte for byte, survives a worker that dies, and fails cleanly."""
from __future__ import annotations

import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from contourdtm.cli.build import run_build
from contourdtm.cli.main import cli

distributed = pytest.importorskip("dask.distributed")

CONE = Path(__file__).parent / "data" / "cone.gpkg"
#: --tile-size 32 makes the cone's 100 x 100 grid 16 tiles: tasks on the cluster
ARGS = ["--resolution", "10", "--tile-size", "32"]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as c:
        yield c


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.tif"
    res = CliRunner().invoke(cli, ["build", str(CONE), "-o", str(out), "-j", "1"] + ARGS, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return out.read_bytes()


@pytest.mark.slow
def test_scheduler_gives_the_single_machine_file(cluster, reference, tmp_path):
    out = tmp_path / "dask.tif"
    res = CliRunner().invoke(cli, ["build", str(CONE), "-o", str(out), "--scheduler", cluster.scheduler_address]
                             + ARGS, catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert out.read_bytes() == reference


@pytest.mark.slow
def test_local_dask_gives_the_single_machine_file(reference, tmp_path):
    out = tmp_path / "dask.tif"
    res = CliRunner().invoke(cli, ["build", str(CONE), "-o", str(out), "--dask", "-j", "2"] + ARGS,
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert out.read_bytes() == reference


class DieOnce:
    """Runs ``fn``, except the first time on any worker: that worker's process exits."""

    def __init__(self, fn, marker):
        self.fn, self.marker = fn, marker

    def __call__(self, arg):
        if not os.path.exists(self.marker):
            Path(self.marker).touch()
            os._exit(1)
        return self.fn(arg)


def always_fails(arg):
    raise RuntimeError("this task fails")


class Wrapped:
    """A client whose tasks run through ``wrap(fn)`` (how a test kills a worker mid-run)."""

    def __init__(self, client, wrap):
        self.client, self.wrap = client, wrap

    def scheduler_info(self):
        return self.client.scheduler_info()

    def submit(self, fn, arg, **kw):
        return self.client.submit(self.wrap(fn), arg, **kw)


@pytest.mark.slow
def test_a_worker_that_dies_mid_run_is_replaced(cluster, reference, tmp_path):
    """The scheduler reruns the lost task on another worker (the nanny restarts the dead one):
    the run finishes with the same file."""
    marker = tmp_path / "died"
    with distributed.Client(cluster) as client:
        out = tmp_path / "dask.tif"
        run_build(str(CONE), str(out), resolution=10.0, tile=32, progress=False,
                  executor=Wrapped(client, lambda fn: DieOnce(fn, str(marker))))
    assert marker.exists()  # a worker did die
    assert out.read_bytes() == reference


@pytest.mark.slow
def test_a_task_that_fails_leaves_no_file(cluster, tmp_path):
    with distributed.Client(cluster) as client:
        out = tmp_path / "dask.tif"
        with pytest.raises(RuntimeError, match="this task fails"):
            run_build(str(CONE), str(out), resolution=10.0, tile=32, progress=False,
                      executor=Wrapped(client, lambda fn: always_fails))
    assert list(tmp_path.iterdir()) == []


def test_faces_refined_on_the_cluster_equal_those_refined_here(cluster):
    """test_faces' case of faces refined independently, its faces as tasks on the cluster."""
    import numpy as np

    from contourdtm.faces import decompose
    from test_faces import refinement_case

    cs, s, fr = refinement_case()
    here = decompose(cs, s, fr, 3.0, jobs=1)
    with distributed.Client(cluster) as client:
        there = decompose(cs, s, fr, 3.0, executor=client)
    assert here.n_split > 0
    for name in ("points", "simplices", "neighbors", "constrained", "face", "seg"):
        np.testing.assert_array_equal(getattr(here, name), getattr(there, name))


def test_an_unreachable_scheduler_is_a_clear_error():
    from contourdtm.errors import InputError
    from contourdtm.parallel import dask_client

    with pytest.raises(InputError, match="cannot reach the Dask scheduler"):
        with dask_client("tcp://127.0.0.1:1", timeout="1s"):
            pass
