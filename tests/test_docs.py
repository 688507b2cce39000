"""The documentation site: ``mkdocs build --strict`` (broken links, anchors, API references and
command-line help markers fail it), and the gallery's figures."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    for mod in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        pytest.importorskip(mod)
    site = tmp_path / "site"
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                          "-d", str(site)], cwd=ROOT, capture_output=True, text=True, check=False,
                         env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert res.returncode == 0, res.stderr[-4000:]
    api = (site / "api" / "pipeline" / "index.html").read_text()
    assert 'id="contourdtm.pipeline.build"' in api and 'id="contourdtm.pipeline.build_tin"' in api
    assert ":func:" not in api  # the docstrings' roles became links or code
    cli = (site / "cli" / "index.html").read_text()
    for cmd in ("build", "check", "qc", "demo"):  # each subcommand's --help, from the package
        assert f"contourdtm {cmd} [OPTIONS]" in cli, cmd
    assert "--spot-heights" in cli and "--truth" in cli


def test_gallery_figures_exist_and_are_small():
    page = (DOCS / "gallery.md").read_text()
    figs = re.findall(r"!\[[^\]]*\]\((gallery/[^)]+\.png)\)", page)
    assert len(figs) >= 3
    for f in figs:
        p = DOCS / f
        assert p.exists(), f
        assert p.stat().st_size < 300_000, (f, p.stat().st_size)
