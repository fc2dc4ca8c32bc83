"""Image payloads in and out: ROS/Foxglove raw encodings and compressed (JPEG/PNG) bytes.

logproc carries images as uint8 (H, W) mono or (H, W, 3) RGB. Raw encodings are the
``sensor_msgs/Image`` / ``foxglove.RawImage`` names; 16-bit data keeps its top 8 bits.
"""

from __future__ import annotations

import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]


class ImageDecodeError(ValueError):
    """The payload is not a decodable image (the frame is corrupt)."""


class UnknownEncodingError(ValueError):
    """The encoding is not one logproc can decode."""


class ImageTooLargeError(ValueError):
    """The image is larger than the pixel limit (refused before its pixels are allocated)."""

    def __init__(self, width: int, height: int, limit: int) -> None:
        super().__init__(
            f"image is {width}x{height} ({width * height / 1e6:.1f} megapixels), over the "
            f"limit of {limit / 1e6:g} megapixels"
        )
        self.width, self.height, self.limit = width, height, limit


#: The default limit on decoded image size (pixels): far above any camera, far below what
#: a forged header could make the decoder allocate.
MAX_IMAGE_PIXELS = 100_000_000


def _check_pixels(width: int, height: int, max_pixels: int | None) -> None:
    if max_pixels is not None and width * height > max_pixels:
        raise ImageTooLargeError(width, height, max_pixels)


#: Bayer pattern -> OpenCV demosaicing code (its name) to RGB. OpenCV names the pattern by the
#: second row, so ROS ``bayer_rggb`` is OpenCV ``BayerBG`` (as in cv_bridge).
_BAYER_TO_RGB = {
    "rggb": "COLOR_BayerBG2RGB",
    "bggr": "COLOR_BayerRG2RGB",
    "gbrg": "COLOR_BayerGR2RGB",
    "grbg": "COLOR_BayerGB2RGB",
}

#: Raw encoding -> (channels, bytes per channel).
RAW_ENCODINGS: dict[str, tuple[int, int]] = {
    "mono8": (1, 1),
    "8UC1": (1, 1),
    "mono16": (1, 2),
    "16UC1": (1, 2),
    "rgb8": (3, 1),
    "bgr8": (3, 1),
    "8UC3": (3, 1),
    "rgba8": (4, 1),
    "bgra8": (4, 1),
    "8UC4": (4, 1),
    "rgb16": (3, 2),
    "bgr16": (3, 2),
    "rgba16": (4, 2),
    "bgra16": (4, 2),
    **{f"bayer_{p}8": (1, 1) for p in _BAYER_TO_RGB},
    **{f"bayer_{p}16": (1, 2) for p in _BAYER_TO_RGB},
    # 4:2:2 packed: 2 bytes per pixel; ROS "yuv422" is UYVY.
    "yuv422": (2, 1),
    "uyvy": (2, 1),
    "yuyv": (2, 1),
    "yuv422_yuy2": (2, 1),
}

COMPRESSED_FORMATS = ("jpeg", "png")


def decode_raw(
    data: bytes | memoryview | NDArray[np.uint8],
    height: int,
    width: int,
    encoding: str,
    step: int,
    *,
    is_bigendian: bool = False,
    max_pixels: int | None = MAX_IMAGE_PIXELS,
) -> Image:
    """A raw image buffer -> uint8 (H, W) or (H, W, 3) RGB.

    Raises UnknownEncodingError for an encoding not in :data:`RAW_ENCODINGS`,
    ImageDecodeError when the buffer is too small for ``height * step``, and
    ImageTooLargeError over ``max_pixels``.
    """
    import cv2  # imported on first use: `logproc info` and --help need no OpenCV

    enc = encoding.strip()
    if enc not in RAW_ENCODINGS:
        lowered = enc.lower()
        if lowered in RAW_ENCODINGS:
            enc = lowered
        else:
            raise UnknownEncodingError(
                f"unknown raw image encoding {encoding!r} (supported: {', '.join(RAW_ENCODINGS)})"
            )
    channels, depth = RAW_ENCODINGS[enc]
    _check_pixels(width, height, max_pixels)
    row_bytes = width * channels * depth
    step = step or row_bytes
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    if height <= 0 or width <= 0 or step < row_bytes or buf.size < height * step:
        raise ImageDecodeError(
            f"{enc} image {width}x{height} (step {step}) needs {height * step} bytes, got {buf.size}"
        )
    rows = buf[: height * step].reshape(height, step)[:, :row_bytes]
    if depth == 2:
        dtype = np.dtype(">u2" if is_bigendian else "<u2")
        wide = np.ascontiguousarray(rows).view(dtype).reshape(height, width * channels)
        # Keep the top 8 bits: 16-bit sensors are shown and matched as 8-bit.
        pixels = (wide >> 8).astype(np.uint8)
    else:
        pixels = rows
    try:
        if enc.startswith("bayer_"):
            mosaic = np.ascontiguousarray(pixels.reshape(height, width))
            return np.asarray(cv2.cvtColor(mosaic, getattr(cv2, _BAYER_TO_RGB[enc[6:10]])), dtype=np.uint8)
        if channels == 2:
            packed = np.ascontiguousarray(pixels.reshape(height, width, 2))
            code = cv2.COLOR_YUV2RGB_UYVY if enc in ("yuv422", "uyvy") else cv2.COLOR_YUV2RGB_YUY2
            return np.asarray(cv2.cvtColor(packed, code), dtype=np.uint8)
    except cv2.error as err:  # e.g. an odd width for a 4:2:2 or Bayer layout
        raise ImageDecodeError(f"{enc} image {width}x{height} cannot be converted: {err.msg}") from err
    if channels == 1:
        return np.ascontiguousarray(pixels.reshape(height, width))
    img = pixels.reshape(height, width, channels)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    elif channels == 4:
        img = img[:, :, :3]
    return np.ascontiguousarray(img)


def encode_raw(image: Image, encoding: str) -> tuple[bytes, int]:
    """uint8 (H, W) mono or (H, W, 3) RGB -> (buffer, step) in ``encoding`` (little endian).

    16-bit encodings scale by 257 so that :func:`decode_raw` gives the input back.
    """
    import cv2

    img = _check_image(image)
    h, w = img.shape[:2]
    if encoding not in RAW_ENCODINGS:
        raise UnknownEncodingError(f"cannot encode raw image as {encoding!r}")
    channels, depth = RAW_ENCODINGS[encoding]
    if encoding.startswith("bayer_"):
        rgb = _as_rgb(img)
        pattern = encoding[6:10]
        mosaic = np.empty((h, w), dtype=np.uint8)
        index = {"r": 0, "g": 1, "b": 2}
        for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
            mosaic[dy::2, dx::2] = rgb[dy::2, dx::2, index[pattern[k]]]
        out: NDArray[np.uint8] = mosaic
    elif channels == 2:
        # BT.601 limited range: what OpenCV's YUV2RGB_UYVY / _YUY2 invert.
        r, g, b = (c.astype(np.float32) for c in np.moveaxis(_as_rgb(img), 2, 0))
        y = 16.0 + 0.257 * r + 0.504 * g + 0.098 * b
        u_full = 128.0 - 0.148 * r - 0.291 * g + 0.439 * b
        v_full = 128.0 + 0.439 * r - 0.368 * g - 0.071 * b
        u = 0.5 * (u_full[:, 0::2] + u_full[:, 1::2])
        v = 0.5 * (v_full[:, 0::2] + v_full[:, 1::2])
        uyvy = encoding in ("yuv422", "uyvy")
        packed = np.empty((h, w, 2), dtype=np.float32)
        packed[:, :, 1 if uyvy else 0] = y
        chroma = packed[:, :, 0 if uyvy else 1]
        chroma[:, 0::2] = u
        chroma[:, 1::2] = v
        out = np.clip(packed + 0.5, 0, 255).astype(np.uint8)
    elif channels == 1:
        out = img if img.ndim == 2 else np.asarray(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), np.uint8)
    else:
        rgb = _as_rgb(img)
        out = rgb[:, :, ::-1] if encoding.startswith("bgr") else rgb
        if channels == 4:
            alpha = np.full((h, w, 1), 255, dtype=np.uint8)
            out = np.concatenate([out, alpha], axis=2)
    out = np.ascontiguousarray(out)
    if depth == 2:
        out16 = out.astype("<u2") * np.uint16(257)
        return out16.tobytes(), w * channels * 2
    return out.tobytes(), w * channels


def encode_compressed(image: Image, fmt: str, *, jpeg_quality: int = 90) -> bytes:
    """uint8 (H, W) or (H, W, 3) RGB -> JPEG or PNG bytes."""
    import cv2

    img = _check_image(image)
    bgr = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        raise UnknownEncodingError(f"cannot compress an image as {fmt!r} (use jpeg or png)")
    if not ok:
        raise ImageDecodeError(f"OpenCV could not encode a {img.shape} image as {fmt}")
    return bytes(buf.tobytes())


def compressed_kind(fmt: str, data: bytes | memoryview | NDArray[Any]) -> str:
    """``jpeg`` / ``png`` / ``other`` from a CompressedImage ``format`` string and the magic bytes.

    ROS writes formats like ``"rgb8; jpeg compressed bgr8"``; Foxglove ``"jpeg"``. Raises
    UnknownEncodingError for formats that are not still images (``compressedDepth``, video).
    """
    head = bytes(data[:8])
    if head[:3] == b"\xff\xd8\xff":
        return "jpeg"
    if head == b"\x89PNG\r\n\x1a\n":
        return "png"
    text = fmt.lower()
    if "compresseddepth" in text or any(v in text for v in ("h264", "h265", "hevc", "av1", "vp9")):
        raise UnknownEncodingError(f"unsupported compressed image format {fmt!r}")
    if any(k in text for k in ("jpeg", "jpg", "png", "webp", "bmp", "tif")) or not text:
        return "other"
    raise UnknownEncodingError(
        f"unknown compressed image format {fmt!r} (supported: jpeg, png; webp/bmp/tiff via OpenCV)"
    )


def _jpeg_header(data: bytes | memoryview | NDArray[Any]) -> tuple[int, int, int] | None:
    """(width, height, colour components) from the JPEG start-of-frame segment, or None."""
    n = len(data)
    i = 2
    while i + 9 < n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        length = (data[i + 2] << 8) | data[i + 3]
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            height = (data[i + 5] << 8) | data[i + 6]
            width = (data[i + 7] << 8) | data[i + 8]
            return width, height, int(data[i + 9])
        i += 2 + length
    return None


def _jpeg_components(data: bytes | memoryview | NDArray[Any]) -> int:
    """Number of colour components from the JPEG start-of-frame segment (0 if not found)."""
    header = _jpeg_header(data)
    return 0 if header is None else header[2]


def compressed_size(data: bytes | memoryview) -> tuple[int, int] | None:
    """(width, height) a JPEG or PNG header declares (None for other formats); raises
    ImageDecodeError for a damaged PNG header."""
    head = bytes(data[:8])
    if head[:3] == b"\xff\xd8\xff":
        header = _jpeg_header(data)
        return None if header is None else (header[0], header[1])
    if head == b"\x89PNG\r\n\x1a\n":
        return _png_size(data)
    return None


def check_pixels(width: int, height: int, max_pixels: int | None = MAX_IMAGE_PIXELS) -> None:
    """ImageTooLargeError when ``width * height`` is over ``max_pixels``."""
    _check_pixels(width, height, max_pixels)


def _png_size(data: bytes | memoryview) -> tuple[int, int]:
    """(width, height) from the PNG IHDR chunk; ImageDecodeError when it is damaged."""
    head = bytes(data[:33])
    if len(head) < 33 or head[12:16] != b"IHDR":
        raise ImageDecodeError(f"corrupt png payload: no IHDR chunk ({len(data)} bytes)")
    if zlib.crc32(head[12:29]) != int.from_bytes(head[29:33], "big"):
        raise ImageDecodeError("corrupt png payload: its IHDR chunk fails its CRC")
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def decode_compressed(
    data: bytes | memoryview | NDArray[Any],
    fmt: str = "",
    *,
    max_pixels: int | None = MAX_IMAGE_PIXELS,
) -> Image:
    """JPEG/PNG (or another OpenCV-readable) bytes -> uint8 (H, W) or (H, W, 3) RGB.

    Mono JPEGs stay (H, W); colour decodes straight to RGB (no extra conversion pass).
    Raises ImageDecodeError when OpenCV cannot decode the bytes (an empty payload too), and
    ImageTooLargeError when the header declares more than ``max_pixels`` (JPEG and PNG are
    refused before decoding).
    """
    import cv2

    if isinstance(data, np.ndarray):
        # Index as Python ints (uint8 scalars would overflow in the JPEG header parse).
        data = np.ascontiguousarray(data, dtype=np.uint8).reshape(-1).tobytes()
    if len(data) == 0:
        raise ImageDecodeError("empty image payload (0 bytes)")
    kind = compressed_kind(fmt, data)
    buf = np.frombuffer(data, dtype=np.uint8)
    if kind == "jpeg":
        header = _jpeg_header(data)
        if header is not None:
            _check_pixels(header[0], header[1], max_pixels)
        flag = cv2.IMREAD_GRAYSCALE if header is not None and header[2] == 1 else cv2.IMREAD_COLOR_RGB
        jpeg = _imdecode(buf, flag)
        if jpeg is None:
            raise ImageDecodeError(f"corrupt JPEG payload ({len(data)} bytes)")
        _check_pixels(jpeg.shape[1], jpeg.shape[0], max_pixels)
        return np.asarray(jpeg, dtype=np.uint8)
    if kind == "png":
        _check_pixels(*_png_size(data), max_pixels)
    decoded = _imdecode(buf, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ImageDecodeError(f"corrupt {kind} image payload ({len(data)} bytes)")
    _check_pixels(decoded.shape[1], decoded.shape[0], max_pixels)
    img: NDArray[Any] = np.asarray(decoded)
    if img.dtype == np.uint16:
        img = (img.astype(np.uint16) >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise ImageDecodeError(f"unsupported {kind} pixel type {img.dtype}")
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
        img = np.asarray(cv2.cvtColor(img, code))
    return np.asarray(img, dtype=np.uint8)


def _imdecode(buf: NDArray[np.uint8], flag: int) -> NDArray[Any] | None:
    import cv2

    try:
        out = cv2.imdecode(buf, flag)
    except cv2.error as err:
        raise ImageDecodeError(f"OpenCV cannot decode the payload: {err.msg}") from err
    return None if out is None else np.asarray(out)


def _check_image(image: Image) -> Image:
    img = np.asarray(image)
    if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"expected uint8 (H, W) or (H, W, 3), got {img.dtype} {img.shape}")
    return np.ascontiguousarray(img)


def _as_rgb(img: Image) -> Image:
    return img if img.ndim == 3 else np.repeat(img[:, :, None], 3, axis=2)
