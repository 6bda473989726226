"""What the full PNG check (``scrbench check``'s inflation of the image data) costs against decoding
the image: why the loaders of a training skip it (docs/reliability.md, docs/measurements.md).

    python -m scrbench.benchmark.perf.png_check

prints one JSON document: milliseconds per 640x480 RGB PNG for the chunk check alone, the chunk
check with the image data inflated, and OpenCV's decode, each the best of 5 repeats of ``number``
calls, and the ratio of the inflating check to the decode.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import timeit
from pathlib import Path

import cv2
import numpy as np

from scrbench.datasets.images import checked_png


def measure(number: int = 50, shape: tuple[int, int] = (480, 640)) -> dict[str, float]:
    """Best-of-5 milliseconds per call of each step on one smooth random RGB PNG of ``shape``."""
    rng = np.random.default_rng(0)
    image = cv2.GaussianBlur(rng.integers(0, 256, (*shape, 3), dtype=np.uint8), (0, 0), 3)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("OpenCV could not encode the test image as PNG")
    data = encoded.tobytes()
    path = Path(tempfile.gettempdir()) / "scrbench-png-check.png"  # only named in error messages

    def best(call) -> float:
        return 1e3 * min(timeit.repeat(call, number=number, repeat=5)) / number

    out = {"chunks_ms": best(lambda: checked_png(data, path, inflate=False)),
           "inflate_ms": best(lambda: checked_png(data, path, inflate=True)),
           "decode_ms": best(lambda: cv2.imdecode(encoded, cv2.IMREAD_COLOR))}
    out["inflate_vs_decode"] = out["inflate_ms"] / out["decode_ms"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--number", type=int, default=50, help="calls per repeat")
    args = parser.parse_args(argv)
    json.dump(measure(args.number), sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
