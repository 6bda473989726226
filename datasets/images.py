"""Image, depth and label decoding with errors that name the file.

Decoding is quiet: a damaged file is one ``DataError``, never a line of the codec's own on the
process's stderr. libpng prints its complaints there itself ("libpng error: IDAT: incorrect data
check", "libpng warning: iCCP: ..."), and redirecting file descriptor 2 around a call would swallow
other threads' output too (``scrbench check`` decodes in threads). So a PNG is checked here first,
in Python: its chunk structure and checksums (a few percent of the decoding time), and, with
``verify`` (what ``scrbench check`` asks for), that its image data inflates to exactly the size its
header announces (as long as decoding itself: the loaders of a training skip it, since a file with
sound checksums and broken image data has to be made so, where truncation and bit rot break the
checksums). libpng then only sees a sound file, reduced to the chunks decoding needs (an ancillary
chunk such as a broken colour profile cannot make it warn). JPEGs are checked for their end-of-image
marker by ``scrbench check``; libjpeg still prints a warning of its own for a JPEG whose
entropy-coded data is damaged and which nonetheless has that marker.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from scrbench.errors import DataError
from scrbench.files import read_regular_bytes

#: Depth maps are 16-bit PNGs in millimetres (7-Scenes convention); 0 means "no depth" (e.g. sky).
DEPTH_SCALE = 1000.0


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: The chunks decoding needs (tRNS: transparency, read with IMREAD_UNCHANGED); others are dropped.
_PNG_KEEP = (b"IHDR", b"PLTE", b"tRNS", b"IDAT", b"IEND")
_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2))
_UNDECODABLE = "cannot decode image (corrupt or unsupported format)"
TRUNCATED_PNG = "truncated PNG (no end chunk)"
#: The last 12 bytes of every complete PNG: the empty IEND chunk and its checksum.
PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def _png_data_size(width: int, height: int, bits_per_pixel: int, interlaced: bool) -> int:
    """Bytes the inflated image data holds: per row, one filter byte and the packed samples."""
    def rows(w: int, h: int) -> int:
        return 0 if w == 0 or h == 0 else h * (1 + (w * bits_per_pixel + 7) // 8)

    if not interlaced:
        return rows(width, height)
    return sum(rows((width - x0 + dx - 1) // dx if width > x0 else 0, (height - y0 + dy - 1) // dy if height > y0
                    else 0) for x0, y0, dx, dy in _ADAM7)


def checked_png(data: bytes, path: str | Path, inflate: bool = True) -> bytes:
    """``data`` (a PNG file's bytes) reduced to the chunks decoding needs, after checking that libpng
    will decode it without a complaint: signature, chunk lengths and checksums, IHDR first, IEND
    last, and (``inflate``) image data that inflates completely to the size the header announces."""
    if not data.startswith(PNG_SIGNATURE):
        raise DataError(path, _UNDECODABLE)
    pos, kept, idat, header = len(PNG_SIGNATURE), [PNG_SIGNATURE], [], None
    while True:
        if pos + 12 > len(data):
            raise DataError(path, TRUNCATED_PNG)
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 12 + length
        if end > len(data):
            raise DataError(path, TRUNCATED_PNG)
        body = data[pos + 8:pos + 8 + length]
        if zlib.crc32(kind + body) != struct.unpack(">I", data[end - 4:end])[0]:
            raise DataError(path, f"corrupt PNG (a {kind.decode('latin-1')!r} chunk fails its checksum)")
        if header is None:
            if kind != b"IHDR" or length != 13:
                raise DataError(path, "corrupt PNG (no header chunk)")
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        if kind in _PNG_KEEP:
            kept.append(data[pos:end])
        pos = end
        if kind == b"IEND":
            break
    width, height, depth, colour, _compression, _filter, interlace = header
    if colour not in _PNG_CHANNELS or depth not in (1, 2, 4, 8, 16) or not width or not height:
        raise DataError(path, f"corrupt PNG (header: {width}x{height}, bit depth {depth}, colour type {colour})")
    if not inflate:
        return b"".join(kept)
    expected = _png_data_size(width, height, depth * _PNG_CHANNELS[colour], interlace == 1)
    inflater = zlib.decompressobj()
    try:
        raw = inflater.decompress(b"".join(idat), expected + 1)
    except zlib.error as exc:
        raise DataError(path, f"corrupt PNG (its image data does not inflate: {exc})") from None
    if len(raw) != expected or not inflater.eof:
        raise DataError(path, f"corrupt PNG (image data of {len(raw)} bytes, its header announces {expected})")
    if interlace != 1 and np.frombuffer(raw, np.uint8)[:: expected // height].max() > 4:
        raise DataError(path, "corrupt PNG (a row has an unknown filter type)")
    return b"".join(kept)


#: OpenCV's imdecode flags (``cv2.IMREAD_*``, stable values), so that importing this module (every
#: scene reader does) does not load OpenCV: only decoding an image does.
IMREAD_UNCHANGED, IMREAD_GRAYSCALE, IMREAD_COLOR = -1, 0, 1


def _read(path: Path, flags: int, verify: bool = False) -> np.ndarray:
    # lazy: loads cv2 ~0.4 s (cold); not every user of this module needs it
    import cv2

    path = Path(path)
    data = read_regular_bytes(path)
    if not data:
        raise DataError(path, "empty file")
    if data.startswith(PNG_SIGNATURE[:4]):
        data = checked_png(data, path, inflate=verify)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if image is None:
        raise DataError(path, _UNDECODABLE)
    return image


def load_gray(path: str | Path, verify: bool = False) -> np.ndarray:
    """Decode an image as single-channel uint8 (SCR backbones take grayscale); ``verify``: check a
    PNG's image data in full first (see the module docstring)."""
    return _read(Path(path), IMREAD_GRAYSCALE, verify)


def load_rgb(path: str | Path) -> np.ndarray:
    """Decode an image as HxWx3 uint8 RGB (what SAM-style mask expanders take)."""
    return np.ascontiguousarray(_read(Path(path), IMREAD_COLOR)[..., ::-1])  # OpenCV decodes BGR


def load_depth(path: str | Path, verify: bool = False) -> np.ndarray:
    """Decode a 16-bit millimetre depth PNG to float32 metres (0 = invalid)."""
    raw = _read(Path(path), IMREAD_UNCHANGED, verify)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DataError(path, f"depth must be a single-channel 16-bit PNG, got {raw.dtype} {raw.shape}")
    return raw.astype(np.float32) / DEPTH_SCALE


def depth_millimetres(depth_m: np.ndarray) -> np.ndarray:
    """Metres (NaN = none) -> the uint16 millimetres a depth PNG stores (0 = invalid, clipped at 65.535 m)."""
    return np.clip(np.nan_to_num(depth_m, nan=0.0) * DEPTH_SCALE, 0, 65535).round().astype(np.uint16)


def load_labels(path: str | Path, verify: bool = False) -> np.ndarray:
    """Decode a uint8 label PNG (values of ``datasets.labels.Label``)."""
    raw = _read(Path(path), IMREAD_UNCHANGED, verify)
    if raw.ndim != 2:
        raise DataError(path, f"labels must be a single-channel image, got shape {raw.shape}")
    return raw.astype(np.uint8)
