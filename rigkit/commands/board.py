"""`rigkit board`: a printable calibration board at true scale (PNG or PDF)."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Write a calibration board for printing, at true scale for the given dpi, with its parameters
written in the bottom margin. The output type follows the extension: .png (the dpi is stored in
the file) or .pdf (the page is exactly the board's physical size). Print at 100% / "actual
size", never "fit to page", then measure one square with a ruler and correct the board file if
the printer scaled it.

Presets live in calib/boards/ (see docs/calibration.md for the format).

example:
  rigkit board --board calib/boards/charuco_a4.yaml --out board.pdf --dpi 300 --margin-mm 10
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", required=True, help="board YAML file (calib/boards/*.yaml)")
    p.add_argument("--out", required=True, help="output .png or .pdf")
    p.add_argument("--dpi", type=float, default=300.0, help="printer resolution (default 300)")
    p.add_argument(
        "--margin-mm", type=float, default=10.0, help="white margin around the board (default 10)"
    )


def run(args) -> int:
    from ..calib.board import board_image, load_board, write_board
    from ..errors import given_by

    with given_by("--board"):
        spec = load_board(args.board)
    path = write_board(spec, args.out, args.dpi, args.margin_mm)
    h, w = board_image(spec, args.dpi, args.margin_mm).shape
    bw, bh = spec.size_m
    print(
        f"wrote {path}: {spec.describe()}; pattern {bw * 1000:.1f} x {bh * 1000:.1f} mm, page "
        f"{w / args.dpi * 25.4:.1f} x {h / args.dpi * 25.4:.1f} mm at {args.dpi:g} dpi"
    )
    return 0
