"""``image``: a user's picture file as the ground, with a given metric scale.

Errors a user can cause raise :class:`egoframe.errors.ConfigError` naming the path, and
the scenario check (:meth:`~egoframe_textures.config.ImageConfig.scenario_checks`) finds
them at validation: a missing file, a folder, a FIFO or device, an unreadable, empty or
oversized file, a file that is not a PNG, JPEG, BMP, TIFF or WebP picture, a truncated
PNG or JPEG, a PNG whose pixel data does not match its header, a side outside
[:data:`MIN_SIDE`, :data:`MAX_SIDE`]. The header is parsed before anything is decoded,
so a 30000² picture costs nothing. The seed is ignored: the picture is the picture.
``tile: mirror`` makes any picture seamless (2×2 mirrored copies).
"""

from __future__ import annotations

import mmap
import os
import stat
import struct
import zlib
from pathlib import Path

import numpy as np

from egoframe.errors import ConfigError
from egoframe.interfaces import Texture, TextureImage

from .base import _LOCK, _LRU, LRU_ENTRIES

MIN_SIDE = 16  # px
MAX_SIDE = 8192  # px (an 8192² RGB picture decodes to 200 MB)
MAX_FILE_BYTES = 256 << 20
MAX_SEGMENTS = 100_000  # PNG chunks / JPEG markers walked at most (a real picture has a few hundred)
FORMATS = "PNG, JPEG, BMP, TIFF or WebP"


class BadPicture(ValueError):
    """What is wrong with a picture file (the message names the file)."""


def picture_path(text: str) -> Path:
    return Path(os.path.expanduser(text))


def check_picture(path: Path) -> tuple[str, int, int]:
    """(format, width, height) of a picture file, from its header; raises :class:`BadPicture`
    for anything that should not reach the decoder."""
    with _open_regular(path) as fh:
        size = os.fstat(fh.fileno()).st_size
        if size == 0:
            raise BadPicture(f"{path} is empty, not a picture")
        if size > MAX_FILE_BYTES:
            raise BadPicture(f"{path} is {size / 2**20:.0f} MiB; a picture may be at most {MAX_FILE_BYTES >> 20} MiB")
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            fmt, w, h = _header(data, path)
    if not (MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE):
        raise BadPicture(f"{path} is {w}×{h} px; each side must be between {MIN_SIDE} and {MAX_SIDE} px")
    return fmt, w, h


def _open_regular(path: Path):
    """The file opened for reading, after checking (on the open file) that it is a regular
    one: a FIFO would block, a device would never end."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise BadPicture(f"file not found: {path}") from None
    except (OSError, ValueError) as exc:  # permission, a name too long, a NUL byte
        raise BadPicture(f"cannot read {str(path)[:200]}: {getattr(exc, 'strerror', None) or exc}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        what = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or special file"
        raise BadPicture(f"{path} is {what}, not a picture file")
    return os.fdopen(fd, "rb")


def _header(data, path: Path) -> tuple[str, int, int]:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return ("PNG", *_png(data, path))
    if data[:3] == b"\xff\xd8\xff":
        return ("JPEG", *_jpeg(data, path))
    if data[:2] == b"BM" and len(data) >= 34:
        return ("BMP", *_bmp(data, path))
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return ("TIFF", *_tiff(data, path))
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return ("WebP", *_webp(data, path))
    raise BadPicture(f"{path} is not an image: not a {FORMATS} file")


def _png(data, path: Path) -> tuple[int, int]:
    """Walks the chunks (IHDR first with a valid CRC, IDAT, IEND, every chunk inside the
    file) and inflates the pixel data to check its size against the header, a few
    MiB at a time: a truncated file or a forged size is refused here, not in a worker."""
    if len(data) < 33 or data[12:16] != b"IHDR" or struct.unpack_from(">I", data, 8)[0] != 13:
        raise BadPicture(f"{path} is not an image: a PNG without its IHDR header")
    if zlib.crc32(data[12:29]) != struct.unpack_from(">I", data, 29)[0]:
        raise BadPicture(f"{path} is corrupt: the PNG header's checksum is wrong")
    w, h, depth, color, _, _, interlace = struct.unpack_from(">IIBBBBB", data, 16)
    if not (MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE):
        return w, h  # refused by the caller, before anything is inflated
    channels = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}.get(color)
    if channels is None or depth not in (1, 2, 4, 8, 16):
        raise BadPicture(f"{path} is corrupt: PNG colour type {color} / bit depth {depth} do not exist")
    expected = _png_bytes(w, h, channels * depth, interlace)
    inflate, got, pos = zlib.decompressobj(), 0, 8
    for _ in range(MAX_SEGMENTS):
        if pos + 12 > len(data):
            raise BadPicture(f"{path} is truncated: the PNG ends before its IEND chunk")
        length, kind = struct.unpack_from(">I4s", data, pos)
        if pos + 12 + length > len(data):
            raise BadPicture(f"{path} is truncated: PNG chunk {kind!r} runs past the end of the file")
        if kind == b"IEND":
            break
        if kind == b"IDAT":
            for start in range(pos + 8, pos + 8 + length, 1 << 20):  # 1 MiB in, at most 4 MiB out at a time
                chunk = data[start: min(start + (1 << 20), pos + 8 + length)]
                while chunk and got <= expected:
                    try:
                        got += len(inflate.decompress(chunk, 1 << 22))
                    except zlib.error:
                        raise BadPicture(f"{path} is corrupt: its PNG pixel data does not inflate") from None
                    chunk = inflate.unconsumed_tail
        pos += 12 + length
    else:
        raise BadPicture(f"{path} is corrupt: more than {MAX_SEGMENTS} PNG chunks")
    if got <= expected:
        got += len(inflate.flush())
    if got != expected:
        raise BadPicture(f"{path} is corrupt: its pixel data holds {got} bytes, the {w}×{h} header says {expected}")
    return w, h


def _png_bytes(w: int, h: int, bits: int, interlace: int) -> int:
    """Inflated size of a PNG's pixel data: per row one filter byte + the packed pixels;
    an Adam7-interlaced picture has seven sub-images."""
    passes = [(0, 0, 1, 1)] if not interlace else [(0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2)]
    total = 0
    for x0, y0, dx, dy in passes:
        pw, ph = (w - x0 + dx - 1) // dx, (h - y0 + dy - 1) // dy
        if pw and ph:
            total += ph * (1 + (pw * bits + 7) // 8)
    return total


def _jpeg(data, path: Path) -> tuple[int, int]:
    """Size from the first SOF marker; the end-of-image marker must follow the first scan
    (FF D9 cannot occur inside entropy-coded data), else the file is truncated."""
    pos, size = 2, None
    for _ in range(MAX_SEGMENTS):
        if pos + 4 > len(data):
            break
        if data[pos] != 0xFF:
            raise BadPicture(f"{path} is corrupt: bad JPEG marker at byte {pos}")
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            pos += 2
            continue
        length = struct.unpack_from(">H", data, pos + 2)[0]
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC) and pos + 9 <= len(data):
            h, w = struct.unpack_from(">HH", data, pos + 5)
            size = (w, h)
        if marker == 0xDA:  # start of scan
            if size is None:
                raise BadPicture(f"{path} is corrupt: a JPEG scan before its frame header")
            if data.find(b"\xff\xd9", pos + 2 + length) < 0:
                raise BadPicture(f"{path} is truncated: the JPEG has no end-of-image marker")
            return size
        pos += 2 + length
    raise BadPicture(f"{path} is truncated or corrupt: no JPEG scan found")


def _bmp(data, path: Path) -> tuple[int, int]:
    offset = struct.unpack_from("<I", data, 10)[0]
    w, h, _, bits, compression = struct.unpack_from("<iiHHI", data, 18)
    rows = (abs(w) * bits + 31) // 32 * 4
    if compression == 0 and offset + rows * abs(h) > len(data):  # uncompressed: the size is known
        raise BadPicture(f"{path} is truncated: the {w}×{abs(h)} BMP needs {offset + rows * abs(h)} bytes, the file has {len(data)}")
    return w, abs(h)


def _tiff(data, path: Path) -> tuple[int, int]:
    order = "<" if data[:2] == b"II" else ">"
    try:
        (ifd,) = struct.unpack_from(order + "I", data, 4)
        (count,) = struct.unpack_from(order + "H", data, ifd)
        tags = {}
        for i in range(min(count, 4096)):
            tag, kind, _, value = struct.unpack_from(order + "HHI4s", data, ifd + 2 + 12 * i)
            tags[tag] = struct.unpack_from(order + ("H" if kind == 3 else "I"), value)[0]
        return tags[256], tags[257]
    except (struct.error, KeyError):
        raise BadPicture(f"{path} is corrupt or truncated: its TIFF header has no picture size") from None


def _webp(data, path: Path) -> tuple[int, int]:
    if struct.unpack_from("<I", data, 4)[0] + 8 > len(data):
        raise BadPicture(f"{path} is truncated: the WebP file is shorter than its header says")
    kind = data[12:16]
    if kind == b"VP8X" and len(data) >= 30:
        w, h = (int.from_bytes(data[24:27], "little") + 1, int.from_bytes(data[27:30], "little") + 1)
        return w, h
    if kind == b"VP8L" and len(data) >= 25:
        bits = int.from_bytes(data[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if kind == b"VP8 " and len(data) >= 30 and data[23:26] == b"\x9d\x01\x2a":
        w, h = struct.unpack_from("<HH", data, 26)
        return w & 0x3FFF, h & 0x3FFF
    raise BadPicture(f"{path} is corrupt: unknown WebP chunk {bytes(kind)!r}")


class ImageTexture(Texture):
    def __init__(self, config):
        self.config = config
        self._path = picture_path(config.path)
        self._check(full=False)

    def _check(self, full: bool = True) -> tuple[str, int, int] | None:
        """(format, width, height) of the picture (``full``), or only that it is a readable
        regular file; a :class:`ConfigError` naming the file otherwise."""
        try:
            if full:
                return check_picture(self._path)
            _open_regular(self._path).close()
        except BadPicture as exc:
            raise ConfigError(f"texture 'image': {exc} (config key 'path')") from None
        return None

    def generate(self, seed: int) -> TextureImage:  # noqa: ARG002 - the seed does not change a picture
        self._check(full=False)
        st = self._path.stat()
        key = ("image", str(self._path.resolve()), st.st_mtime_ns, st.st_size, self.config)
        with _LOCK:
            hit = _LRU.get(key)
            if hit is not None:
                _LRU.move_to_end(key)
                return hit
        img = self._load()
        img.pixels.setflags(write=False)
        with _LOCK:
            _LRU[key] = img
            while len(_LRU) > LRU_ENTRIES:
                _LRU.popitem(last=False)
        return img

    def _load(self) -> TextureImage:
        import cv2

        c, p = self.config, self._path
        _, w, h = self._check()
        try:
            with _open_regular(p) as fh:
                data = np.frombuffer(fh.read(MAX_FILE_BYTES + 1), dtype=np.uint8)
        except (OSError, BadPicture) as exc:
            raise ConfigError(f"texture 'image': cannot read {p}: {getattr(exc, 'strerror', None) or exc} (config key 'path')") from None
        flags = cv2.IMREAD_GRAYSCALE if c.grayscale else cv2.IMREAD_COLOR
        pixels = cv2.imdecode(data, flags) if data.size else None
        if pixels is None or pixels.shape[:2] not in ((h, w), (w, h)):  # (w, h): JPEG EXIF orientation
            raise ConfigError(
                f"texture 'image': {p} is not an image OpenCV can decode ({FORMATS}; header {w}×{h} px) (config key 'path')"
            )
        if pixels.dtype != np.uint8:  # 16-bit PNG/TIFF
            pixels = cv2.convertScaleAbs(pixels, alpha=255.0 / max(float(pixels.max()), 1.0))
        if pixels.ndim == 3:
            pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
        texel = float(c.texel_size)
        h, w = pixels.shape[:2]
        if max(h, w) > c.max_size:
            k = c.max_size / max(h, w)
            nw, nh = max(1, round(w * k)), max(1, round(h * k))
            pixels = cv2.resize(pixels, (nw, nh), interpolation=cv2.INTER_AREA)
            texel *= w / nw  # same metric size
        if c.tile == "mirror":
            top = np.concatenate([pixels, pixels[:, ::-1]], axis=1)
            pixels = np.concatenate([top, top[::-1]], axis=0)
        return TextureImage(np.ascontiguousarray(pixels), texel)

    def __repr__(self) -> str:
        return f"ImageTexture({self.config!r})"
