"""The notebooks under notebooks/ run end to end in their smoke mode (``SB3_MO2_NOTEBOOK_SMOKE=1``) and draw their figures.

Each notebook is executed with nbclient on the ``python3`` kernel (ipykernel installs it into the environment) from
the notebooks directory; in smoke mode a notebook recomputes everything at a tiny scale and writes only into
temporary directories, which the test points at ``tmp_path`` (``TMPDIR``).
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"

#: notebook -> the least number of pictures (image/png outputs) its smoke run draws
EXPECTED_FIGURES = {
    "00_quickstart.ipynb": 4,  # dataset, metrics bars, option rollout, MPO controller rollout
    "01_offline_options.ipynb": 3,  # Figure 3 (termination dots), the alpha sweep, the N sweep
    "02_transfer.ipynb": 4,  # Figure 4, the smdp-vs-mdp ablation, other settings, the controller rollouts
    "03_fourrooms.ipynb": 4,  # the grid, the switch heat maps, the option executions, the transfer curves
}


def _outputs(nb: nbformat.NotebookNode, output_type: str | None = None) -> list[nbformat.NotebookNode]:
    return [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if output_type is None or out.output_type == output_type
    ]


def test_every_notebook_is_tested() -> None:
    assert sorted(p.name for p in NOTEBOOKS.glob("*.ipynb")) == sorted(EXPECTED_FIGURES)


@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_notebook_has_a_parameters_cell(name: str) -> None:
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    tagged = [c for c in nb.cells if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(tagged) == 1, f"{name}: expected one cell tagged 'parameters'"
    assert "SB3_MO2_NOTEBOOK_SMOKE" in tagged[0].source


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", sorted(EXPECTED_FIGURES))
def test_notebook_runs_in_smoke_mode(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("python3")
    except NoSuchKernel:
        pytest.fail(
            "no 'python3' Jupyter kernel: install the dev extra (ipykernel), or `python -m ipykernel install --sys-prefix`"
        )
    # the kernel inherits the environment: smoke mode, temporary files under tmp_path, one thread, headless matplotlib
    monkeypatch.setenv("SB3_MO2_NOTEBOOK_SMOKE", "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))

    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}})
    start = time.time()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.time() - start

    assert not _outputs(nb, "error")
    pictures = [out for out in _outputs(nb) if "image/png" in out.get("data", {})]
    assert len(pictures) >= EXPECTED_FIGURES[name], f"{name}: {len(pictures)} pictures"
    stderr = "".join(out.text for out in _outputs(nb, "stream") if out.name == "stderr")
    assert "Traceback" not in stderr
    text = "".join(out.get("text", "") for out in _outputs(nb, "stream"))
    assert "notebook ran in" in text  # the last cell ran
    print(f"{name}: {elapsed:.0f} s")
