"""Image files through OpenImageIO. Arrays are row 0 on top, as every shadowproof file is."""

from __future__ import annotations

import stat
from pathlib import Path

import numpy as np

from shadowproof.scenes.errors import UserError
from shadowproof.scenes.files import replacing
from shadowproof.scenes.limits import MAX_PIXELS


def _oiio():
    """OpenImageIO, imported when an image is first read or written: a verb that touches
    no image (``--help``, ``gate``) never loads it."""
    import OpenImageIO

    return OpenImageIO


class ImageError(UserError):
    """An image file that cannot be read, or has the wrong size or channels."""


#: Most channels an image read may have (RGBA, and room for a few more).
MAX_CHANNELS = 16
#: Largest image file read: MAX_PIXELS pixels of four float32 channels, uncompressed, and
#: room for its header. A bigger file (a sparse file, a device) is refused unread.
MAX_IMAGE_BYTES = MAX_PIXELS * 4 * 4 + 2**20
#: What to do about a file the decoder refuses.
READ_HINT = "write it again as a PNG or an OpenEXR file at the camera's resolution"


def _check_image_file(path: Path) -> None:
    """A regular file of at most :data:`MAX_IMAGE_BYTES`: never a FIFO (which would block),
    a device (``/dev/zero``) or a huge sparse file.

    Raises
    ------
    ImageError
    """
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ImageError(f"{path}: no such image file") from None
    except OSError as exc:
        raise ImageError(f"{path}: cannot read image: {exc.strerror or exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise ImageError(
            f"{path}: not a regular file (a FIFO, device or folder); give an image file"
        )
    if info.st_size > MAX_IMAGE_BYTES:
        raise ImageError(
            f"{path}: {info.st_size} bytes, more than any image of at most {MAX_PIXELS} "
            f"pixels ({MAX_IMAGE_BYTES} bytes); {READ_HINT}"
        )


def _decoder_words(buf) -> str:
    """The decoder's own message on one line (OpenImageIO's may span several)."""
    return " ".join(buf.geterror().split()) or "unknown decoder error"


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


def read_image(path, *, codes8: bool = False) -> np.ndarray:
    """Read any image OpenImageIO knows as float32, (H, W, C), row 0 on top.

    8- and 16-bit files are scaled to [0, 1]. With ``codes8`` the pixels are uint8 codes
    0 .. 255 instead: an 8-bit file's exact values (a class map's colours), without the
    float conversion.

    Raises
    ------
    ImageError
        When the file is missing or unreadable.
    """
    path = Path(path)
    _check_image_file(path)
    oiio = _oiio()
    buf = oiio.ImageBuf(str(path))
    if buf.has_error:
        raise ImageError(f"{path}: cannot read image ({_decoder_words(buf)}); {READ_HINT}")
    spec = buf.spec()  # the header's size, checked before any pixel is decoded
    if spec.width * spec.height > MAX_PIXELS or spec.nchannels > MAX_CHANNELS:
        raise ImageError(
            f"{path}: size: the header declares {spec.width}x{spec.height} pixels of "
            f"{spec.nchannels} channel(s); images hold at most {MAX_PIXELS} pixels "
            f"(scenes/limits.py MAX_PIXELS) and {MAX_CHANNELS} channels"
        )
    pixels = buf.get_pixels(oiio.UINT8 if codes8 else oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise ImageError(f"{path}: cannot read image ({_decoder_words(buf)}); {READ_HINT}")
    pixels = np.asarray(pixels, np.uint8 if codes8 else np.float32)
    return pixels.reshape(pixels.shape[0], pixels.shape[1], -1)
