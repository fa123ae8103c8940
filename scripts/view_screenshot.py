"""Screenshot of a ``hopper view`` page after a click on one cell, in headless Chromium.

    python scripts/view_screenshot.py PAGE.html --cell I,J --out docs/img/view_screenshot.png

Loads the page from ``file://``, hovers and clicks cell ``(I, J)`` of the map (the recorded
cell nearest to it plays), waits ``--frames`` animation frames and writes a PNG of the whole
page.  Needs ``/usr/bin/chromium`` (``apt-get install -y chromium``) and websocket-client.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from cdp_browser import Browser


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("page", help="the page written by hopper view")
    p.add_argument("--cell", required=True, metavar="I,J", help="map cell to click")
    p.add_argument("--frames", type=int, default=22, help="frames to wait (default 22)")
    p.add_argument("--out", required=True, help="PNG to write")
    args = p.parse_args()
    i, j = (int(v) for v in args.cell.split(","))
    with Browser(width=1000, height=1400) as b:
        b.navigate(Path(args.page).resolve().as_uri())
        b.wait_for("document.body.dataset.ready === '1'")
        xy = json.loads(b.evaluate(f"JSON.stringify(hopperView.cellCenter({i}, {j}))"))
        b.click(xy["x"], xy["y"])
        b.wait_for(f"+document.getElementById('player').dataset.frame >= {args.frames}")
        b.mouse("moved", xy["x"], xy["y"])
        print(b.evaluate("document.getElementById('playing').textContent"))
        b.screenshot(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
