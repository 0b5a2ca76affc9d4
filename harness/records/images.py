"""Image files through OpenImageIO. Arrays are row 0 on top, as every shadowproof file is."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import replacing


def _oiio():
    """OpenImageIO, imported when an image is first read or written: a verb that touches
    no image (``--help``, ``gate``) never loads it."""
    import OpenImageIO

    return OpenImageIO


class ImageError(UserError):
    """An image file that cannot be read, or has the wrong size or channels."""


#: PNG writing: zlib level 1 and no per-row filter. The class maps and masks written as PNG
#: are a few flat colours, which deflate alone compresses to about the same size; the
#: default filter search and level 6 took six times longer (lossless either way).
PNG_ATTRIBUTES = {"png:compressionLevel": 1, "png:filter": 8}  # 8: PNG_FILTER_NONE


def _write(path: Path, array: np.ndarray, fmt) -> None:
    path = Path(path)
    # The package's atomic writer, the extension kept (it tells OpenImageIO the format).
    with replacing(path, suffix=path.suffix, prefix=f".{path.stem}-") as temporary:
        tmp = str(temporary)
        pixels = np.ascontiguousarray(array)
        if pixels.ndim == 2:  # (H, W) is one channel: said so, as write_image takes a
            pixels = pixels[..., None]  # 2-D array for rows of interleaved channels
        height, width, channels = pixels.shape
        spec = _oiio().ImageSpec(width, height, channels, fmt)
        if path.suffix.lower() == ".png":
            for name, value in PNG_ATTRIBUTES.items():
                spec.attribute(name, value)
        # An ImageOutput straight from the array: an ImageBuf would copy it first.
        out = _oiio().ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            error = _oiio().geterror() if out is None else out.geterror()
            raise OSError(f"{path}: cannot write image: {error}")
        written = out.write_image(pixels)
        if not out.close() or not written:
            raise OSError(f"{path}: cannot write image: {out.geterror()}")


def write_exr(path, array: np.ndarray) -> None:
    """Write a float32 EXR: ``array`` is (H, W) or (H, W, C); NaN is kept."""
    _write(path, np.asarray(array, np.float32), _oiio().FLOAT)


def write_png(path, rgb: np.ndarray) -> None:
    """Write an 8-bit PNG from (H, W, 3) or (H, W) uint8."""
    _write(path, np.asarray(rgb, np.uint8), _oiio().UINT8)


def read_image(path) -> np.ndarray:
    """Read any image OpenImageIO knows as float32, (H, W, C), row 0 on top.

    8- and 16-bit files are scaled to [0, 1].

    Raises
    ------
    ImageError
        When the file is missing or unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: no such image file")
    buf = _oiio().ImageBuf(str(path))
    if buf.has_error:
        raise ImageError(f"{path}: cannot read image: {buf.geterror().strip()}")
    pixels = buf.get_pixels(_oiio().FLOAT)
    if pixels is None or buf.has_error:
        raise ImageError(f"{path}: cannot read image: {buf.geterror().strip()}")
    pixels = np.asarray(pixels, np.float32)
    return pixels.reshape(pixels.shape[0], pixels.shape[1], -1)
