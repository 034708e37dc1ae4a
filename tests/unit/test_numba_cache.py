"""Unit tier: numba's disk cache follows every kernel source (autopilot/__init__.py), so an edit
of a file whose kernels another file's cached kernels inline cannot leave the old code running."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import autopilot


def test_the_cache_directory_is_named_after_the_kernel_sources(tmp_path, monkeypatch):
    assert os.environ["NUMBA_CACHE_DIR"].endswith(autopilot._kernel_sources_hash())
    for package in autopilot._KERNEL_PACKAGES:
        shutil.copytree(autopilot._ROOT / package, tmp_path / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(autopilot, "_ROOT", tmp_path)
    before = autopilot._kernel_sources_hash()
    assert before == autopilot._kernel_sources_hash(), "the name is reproducible"
    outer = tmp_path / "autopilot" / "control" / "outer.py"
    outer.write_text(outer.read_text() + "\n# an edit of a kernel that controller.py inlines\n")
    assert autopilot._kernel_sources_hash() != before, "an edited kernel source must change the cache directory"
    edited = autopilot._kernel_sources_hash()
    cli = tmp_path / "auv_tools" / "cli.py"
    cli.write_text(cli.read_text() + "\n# no kernel here\n")
    assert autopilot._kernel_sources_hash() == edited, "files without kernels keep the cache"


def test_a_child_process_keeps_the_same_directory(monkeypatch):
    here = os.environ["NUMBA_CACHE_DIR"]
    monkeypatch.setenv("NUMBA_CACHE_DIR", here)
    assert autopilot._numba_cache_dir() == here, "an inherited directory is not nested again"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(Path(here).parent))
    assert autopilot._numba_cache_dir() == here, "a user's cache root gets the sources' directory inside"
