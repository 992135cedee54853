"""Halves the contact sheets under a folder in place, each 2 x 2 block of pixels
averaged (Pillow's Image.reduce): what docs/results keeps of `nbf eval`'s sheets,
384 x 384 renders shown at 192 x 192 with the captions at the font's own 8 pixels.
The figures are unchanged: `nbf eval` scores the full-size renders before this runs.
Only sheets of that width (two 384-pixel columns) are halved, so a second run, or a
sheet already kept, changes nothing.

usage: python3 scripts/halve_sheets.py FOLDER   (needs Pillow: pip install pillow)
"""

import pathlib
import sys

from PIL import Image

# A sheet of `nbf eval --width 384`: image and error side by side.
FULL_WIDTH = 2 * 384


def main() -> None:
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    for path in sorted(pathlib.Path(sys.argv[1]).rglob("sheet.png")):
        with Image.open(path) as image:
            if image.width != FULL_WIDTH:
                print(f"{path}: {image.width} x {image.height}, left as it is")
                continue
            halved = image.convert("RGB").reduce(2)
        halved.save(path, optimize=True)
        print(f"{path}: {halved.width} x {halved.height}")


if __name__ == "__main__":
    main()
