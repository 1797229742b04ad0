"""docs/example.ipynb runs top to bottom (nbclient, a fresh kernel, a private reference cache)
and shows images — the approx and reference `Image`s through `_repr_png_`, and the side by side."""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "docs" / "example.ipynb"


def test_example_notebook_runs(tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("VOLUMELIGHT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT))  # the kernel imports this tree
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    pngs = [
        o["data"]["image/png"]
        for o in outputs
        if o.output_type in ("display_data", "execute_result") and "image/png" in o.get("data", {})
    ]
    assert len(pngs) >= 3, [o.output_type for o in outputs]  # approx, reference, side by side
    for data in pngs:
        assert base64.b64decode(data)[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "side_by_side.png").is_file()
    text = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "relmse" in text and "noise floor" in text


def test_image_repr_png_is_exposure_normalised():
    import io

    import matplotlib.image

    from scenes import Image
    from scenes.image import auto_exposure, preview

    rng = np.random.default_rng(0)
    pixels = (rng.random((16, 12, 3)) * 0.01).astype("f4")
    image = Image(pixels)
    shown = matplotlib.image.imread(io.BytesIO(image._repr_png_()))[..., :3]
    assert shown.shape == (16, 12, 3)
    exposure = auto_exposure(pixels)
    lum = pixels.astype(float) @ [0.2126, 0.7152, 0.0722]
    assert abs(np.percentile(lum, 99) * 2**exposure - 0.8) < 1e-9  # 99th percentile → 0.8
    assert np.abs(shown - preview(pixels, exposure)).max() <= 1 / 255 + 1e-6
    assert shown.max() > 0.5  # dim data is brightened for display
    assert auto_exposure(np.zeros((4, 4, 3))) == 0.0
