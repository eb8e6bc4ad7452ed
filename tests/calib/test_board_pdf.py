"""`rigkit board --out board.pdf` is lossless: PDFium's rasterisation of the page at the board's
dpi equals the board image pixel for pixel, and the page has the board's physical size."""

from pathlib import Path

import numpy as np
import pytest

from rigkit.calib.board import board_image, load_board
from rigkit.cli import main
from rigkit.io.pdf import pdf_bytes

pdfium = pytest.importorskip("pypdfium2", reason="pypdfium2 (the [test] extra) renders PDFs")
BOARDS = Path(__file__).resolve().parents[2] / "calib" / "boards"


def _render(path, width_px: int) -> np.ndarray:
    page = pdfium.PdfDocument(str(path))[0]
    pw, ph = page.get_size()
    # PDFium sizes the bitmap from float32 points; aim a hair under the width so it rounds to it
    bm = page.render(scale=(width_px - 0.01) / pw, grayscale=True, no_smoothimage=True)
    return bm.to_numpy(), (pw, ph)


@pytest.mark.parametrize(("board", "dpi"), [("charuco_a4", 300), ("opencv_chessboard_9x6", 150)])
def test_board_pdf_rasterises_to_the_exact_board(board, dpi, tmp_path):
    spec = load_board(BOARDS / f"{board}.yaml")
    out = tmp_path / "board.pdf"
    assert main(["board", "--board", str(BOARDS / f"{board}.yaml"), "--out", str(out)]
                + ["--dpi", str(dpi)]) == 0  # fmt: skip
    img = board_image(spec, dpi)
    got, (pw, ph) = _render(out, img.shape[1])
    assert got.shape == img.shape
    assert np.array_equal(got, img)  # every pixel, the anti-aliased caption included
    h, w = img.shape
    assert pw == pytest.approx(w / dpi * 72, abs=0.01) and ph == pytest.approx(
        h / dpi * 72, abs=0.01
    )
    assert b"DCTDecode" not in out.read_bytes()  # no JPEG anywhere


def test_pdf_bytes_refuses_colour_and_bad_dpi():
    with pytest.raises(ValueError, match="img"):
        pdf_bytes(np.zeros((4, 4, 3), np.uint8), 300)
    with pytest.raises(ValueError, match="dpi"):
        pdf_bytes(np.zeros((4, 4), np.uint8), 0)


@pytest.mark.parametrize(
    ("dpi", "margin"), [("100000", "10"), ("5000", "10"), ("300", "1e9"), ("1200", "20000")]
)
def test_board_size_and_dpi_are_bounded_before_any_allocation(dpi, margin, tmp_path, capsys):
    """`rigkit board --dpi 100000` once tried to allocate 1.4 TB ("internal error")."""
    out = tmp_path / "b.png"
    argv = ["board", "--board", str(BOARDS / "charuco_a4.yaml"), "--out", str(out)]
    assert main([*argv, "--dpi", dpi, "--margin-mm", margin]) == 2
    err = capsys.readouterr().err.strip()
    assert "lower --dpi or --margin-mm" in err and len(err.splitlines()) == 1
    assert not out.exists()
