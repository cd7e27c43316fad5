"""The notebooks run from top to bottom (with small settings), so they cannot rot.

Each runs in a kernel of the interpreter running the tests (a kernelspec written to a temporary directory), with
the repository root as working directory; parameters are injected after the cell tagged ``parameters``, the way
papermill does.
"""

from __future__ import annotations

import base64
import json
import re
import struct
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

from tests import ROOT

KERNEL = "hybridopt-tests"


@pytest.fixture(scope="module")
def kernel_specs(tmp_path_factory) -> KernelSpecManager:
    kernels = tmp_path_factory.mktemp("kernels")
    spec = kernels / KERNEL
    spec.mkdir()
    argv = [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"]
    spec.joinpath("kernel.json").write_text(
        json.dumps({"argv": argv, "display_name": KERNEL, "language": "python", "env": {"OPENBLAS_NUM_THREADS": "1"}})
    )
    return KernelSpecManager(kernel_dirs=[str(kernels)])


def run_notebook(path: Path, specs: KernelSpecManager, parameters: str | None = None) -> nbformat.NotebookNode:
    nb = nbformat.read(path, as_version=4)
    if parameters:
        at = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
        nb.cells.insert(at + 1, nbformat.v4.new_code_cell(parameters, metadata={"tags": ["injected-parameters"]}))
    km = KernelManager(kernel_name=KERNEL, kernel_spec_manager=specs)
    NotebookClient(nb, km=km, timeout=300, resources={"metadata": {"path": str(ROOT)}}).execute()
    return nb


def _text(nb: nbformat.NotebookNode) -> str:
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _images(nb: nbformat.NotebookNode) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _cells_missing_figures(nb: nbformat.NotebookNode) -> list[str]:
    """The code cells that do not show one PNG per ``show(...)`` call in their source, each at least 100 pixels
    wide and high: the notebooks show every figure through that helper."""
    missing = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        calls = len(re.findall(r"^\s*show\(", cell.source, re.MULTILINE))
        pngs = [base64.b64decode(o["data"]["image/png"]) for o in cell.outputs if "image/png" in o.get("data", {})]
        sizes = [struct.unpack(">II", png[16:24]) for png in pngs if png.startswith(b"\x89PNG\r\n\x1a\n")]
        if len(pngs) != calls or len(sizes) != calls or any(min(size) < 100 for size in sizes):
            missing.append(cell.source.splitlines()[0])
    return missing


def test_continuation_sweep_notebook(kernel_specs):
    # the walking problem at two speeds: a cold start and a warm start in about a second; a 3 x 2 sweep on two
    # workers
    params = (
        'PROBLEM = "robots/rabbit/walk.yaml"\nSPEEDS = [0.55, 0.65]\n'
        'GRID = {"speed": "0.35:0.55:0.1", "period": "0.4,0.45"}\nWORKERS = 2'
    )
    nb = run_notebook(ROOT / "notebooks/continuation_sweep.ipynb", kernel_specs, params)
    text = _text(nb)
    assert text.count("Solve_Succeeded") == 2 and "2 gaits ['v0_550', 'v0_650']" in text
    assert "6 of 6 gaits solved" in text and "'rabbit_walk_period0.4.h5', 'rabbit_walk_period0.45.h5'" in text
    assert _images(nb) == 5  # progress, solution family, library and gait figures, the sweep's heat maps
    assert _cells_missing_figures(nb) == []


def test_g1_library_notebook(kernel_specs):
    nb = run_notebook(ROOT / "notebooks/g1_library.ipynb", kernel_specs)
    expected = "g1_run.h5" if (ROOT / "library/g1_run.h5").exists() else "rabbit_run.h5"
    text = _text(nb)
    assert f"{expected}: robot" in text and "peak torque" in text
    assert _images(nb) == 3  # the library's rows, the library figure, the gait figure
    assert _cells_missing_figures(nb) == []
