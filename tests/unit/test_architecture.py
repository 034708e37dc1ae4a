"""Unit tier: the layers are one-way (docs/architecture.md). The import-linter contracts of
pyproject.toml hold on the code as it is, and break on a reversed import, so the check is
not vacuous. Imports are read from the source files (grimp): nothing is run."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from importlinter import configuration
from importlinter.application.app_config import settings
from importlinter.application.use_cases import lint_imports

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"
CONTRACTS = [c["name"] for c in tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]["contracts"]]


class _WithExtraImport:
    """The real import graph plus one import that the code does not have."""

    def __init__(self, builder, importer: str, imported: str):
        self.builder, self.importer, self.imported = builder, importer, imported

    def build(self, **kwargs):
        graph = self.builder.build(**kwargs)
        graph.add_import(importer=self.importer, imported=self.imported, line_number=1, line_contents="import")
        return graph


def lint(capsys, extra: tuple[str, str] | None = None) -> tuple[bool, str]:
    """(passed, report text with its line breaks folded) of the pyproject contracts, on the code
    plus `extra` (importer, imported)."""
    configuration.configure()
    if extra is not None:
        settings.configure(GRAPH_BUILDER=_WithExtraImport(settings.GRAPH_BUILDER, *extra))
    capsys.readouterr()
    try:
        kept = lint_imports(config_filename=str(PYPROJECT), cache_dir=None, no_logo=True)
    finally:
        configuration.configure()
    return kept, " ".join(capsys.readouterr().out.split())


def broken(out: str) -> list[str]:
    assert all(f"{name} KEPT" in out or f"{name} BROKEN" in out for name in CONTRACTS), out
    return [name for name in CONTRACTS if f"{name} BROKEN" in out]


def test_every_contract_is_kept(capsys):
    kept, out = lint(capsys)
    assert kept and broken(out) == [] and len(CONTRACTS) >= 4, out


@pytest.mark.parametrize("importer, imported, contract", [
    ("autopilot.control.outer", "autopilot.runtime.app", "Layers"),          # a law reaching up into the process
    ("autopilot.links.gcs.service", "autopilot.vehicle.modes", "Layers"),    # links knowing the modes
    ("autopilot.control.inner", "asyncio", "Control laws are pure"),
    ("autopilot.control.controller", "autopilot.config_io", "Control laws are pure"),
    ("simulator.sitl", "autopilot.control.controller", "The simulator shares only"),
    ("autopilot.vehicle.supervisor", "time", "Supervisor, guidance and missions"),
])
def test_a_reversed_import_breaks_a_contract(capsys, importer, imported, contract):
    kept, out = lint(capsys, (importer, imported))
    assert not kept and f"{importer} -> {imported}" in out, f"{importer} -> {imported} should be reported: {out}"
    assert any(name.startswith(contract) for name in broken(out)), f"'{contract}…' should be broken: {out}"
