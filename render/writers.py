"""Atomic image and animation writers: PNG, GIF, MP4.

Every writer goes through `render.atomic.AtomicFile` (the project's one atomic-write rule): a
run killed mid-write never leaves a truncated file under the final name.

GIFs are streamed: GifWriter keeps only the previous frame, encoding each frame as it arrives.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
from PIL import Image

from .atomic import AtomicFile

__all__ = [
    "write_png",
    "write_gif",
    "write_mp4",
    "gif_delays_cs",
    "GifWriter",
    "Mp4Writer",
    "AnimationWriter",
    "fixed_palette",
]

MP4_MISSING = "MP4 needs imageio-ffmpeg: pip install 'taichi-pbf[mp4]'"


def _as_image_array(img):
    a = np.asarray(img)
    if a.dtype == bool:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise ValueError(f"expected an (H, W), (H, W, 3) or (H, W, 4) image, got {a.shape}")
    return np.ascontiguousarray(a)


def _as_rgb_frame(frame):
    a = _as_image_array(frame)
    if a.ndim == 2:
        return np.repeat(a[..., None], 3, axis=2)
    return np.ascontiguousarray(a[..., :3])


def write_png(path, img, *, compress_level=6):
    """Write a uint8 (H, W), (H, W, 3) or (H, W, 4) image as PNG, atomically. Returns the path."""
    pil = Image.fromarray(_as_image_array(img))
    f = AtomicFile(path)
    try:
        pil.save(f.file, format="PNG", compress_level=int(compress_level))
    except BaseException:
        f.abort()
        raise
    return f.commit()


def gif_delays_cs(n_frames, fps):
    """Per-frame GIF delays in 1/100 s whose running total tracks n/fps as closely as possible.

    GIF delays are whole centiseconds, so 60 fps alternates 2, 1, 2 cs...: rounding the cumulative
    ideal time (not each frame) keeps the total within 5 ms of n_frames / fps.
    """
    fps = float(fps)
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    k = np.arange(n_frames + 1, dtype=np.float64)
    cum = np.floor(k * (100.0 / fps) + 0.5).astype(np.int64)
    return np.diff(cum).tolist()


class _Writer:
    """A streaming writer: `append` frames, then `close` (commit) or `abort` (leave nothing);
    as a context manager it commits on success and aborts on an exception."""

    def _open(self, path, fps) -> None:
        """Check the frame rate and open the temp file beside `path` that close() renames."""
        self.fps = float(fps)
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self._file = AtomicFile(path)

    def write_all(self, frames):
        """Append every frame of an iterable, then close (abort on an error). Returns the
        path."""
        with self:
            for frame in frames:
                self.append(frame)
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False


class GifWriter(_Writer):
    """Streaming GIF writer: append frames one at a time; loops forever by default.

    Each frame is quantised on its own (exact palette when it has <= 256 colours, else a fast
    octree palette, never dithered, so flat backgrounds stay flat) and only the rectangle that
    changed since the previous frame is stored. Memory use is one frame, however long the run.

    With `palette` (up to 256 RGB colours, uint8 (n, 3)), every frame is instead mapped straight
    to that one palette (nearest colour, no dither; see `fixed_palette`): no per-frame
    quantisation, and only the pixels whose palette index changed are stored.

    Note for viewers: browsers show delays under 2 cs as 10 cs, so GIFs above 50 fps play slowly
    there (the file itself is correct; Pillow and most players honour it).
    """

    def __init__(self, path, fps, *, loop=0, palette=None):
        self._open(path, fps)
        self._loop = int(loop)
        self._prev = None
        self._count = 0
        self._elapsed_cs = 0
        self._palette = None if palette is None else _PaletteMap(palette)

    @property
    def frames_written(self):
        return self._count

    @property
    def duration_s(self):
        """Total playing time of the frames written so far, as stored in the file."""
        return self._elapsed_cs / 100.0

    def append(self, frame):
        if self._file is None:
            raise ValueError("GifWriter is closed")
        rgb = _as_rgb_frame(frame)
        if self._palette is not None:
            # The indices are the picture: compare, crop and encode those.
            rgb = self._palette.indices(rgb)
        h, w = rgb.shape[:2]
        if w > 65535 or h > 65535:
            raise ValueError(f"GIF frames are at most 65535 px a side, got {w}x{h}")
        out = self._file.file
        if self._prev is None:
            out.write(b"GIF89a" + struct.pack("<HHBBB", w, h, 0, 0, 0))
            # NETSCAPE2.0 application extension: loop count (0 = forever).
            out.write(b"\x21\xff\x0bNETSCAPE2.0\x03\x01" + struct.pack("<H", self._loop) + b"\x00")
            box = (0, 0, w, h)
        elif self._prev.shape != rgb.shape:
            raise ValueError(
                f"frame {self._count} is {w}x{h}, the first was "
                f"{self._prev.shape[1]}x{self._prev.shape[0]}"
            )
        else:
            box = _changed_box(self._prev, rgb)

        # Delay of frame n from the rounded cumulative time, so any prefix of the file is also
        # timed right (and nothing needs to be known in advance about the frame count).
        n = self._count
        end_cs = int(np.floor((n + 1) * (100.0 / self.fps) + 0.5))
        delay = end_cs - self._elapsed_cs

        if box is None:
            # Nothing changed: a 1x1 fully transparent frame keeps the frame count and timing.
            table, bits, interlace, lzw = _encode_indices(np.zeros((1, 1), np.uint8), b"\0" * 6)
            left, top, fw, fh, transparent = 0, 0, 1, 1, True
        else:
            x0, y0, x1, y1 = box
            if self._palette is not None:
                idx, palette = rgb[y0:y1, x0:x1], self._palette.table
            else:
                idx, palette = _quantize(rgb[y0:y1, x0:x1])
            table, bits, interlace, lzw = _encode_indices(idx, palette)
            left, top, fw, fh, transparent = x0, y0, x1 - x0, y1 - y0, False

        # Graphic control extension: disposal 1 (keep), so unchanged pixels show through.
        packed = (1 << 2) | (1 if transparent else 0)
        out.write(b"\x21\xf9\x04" + struct.pack("<BHB", packed, delay, 0) + b"\x00")
        out.write(b"\x2c" + struct.pack("<HHHHB", left, top, fw, fh, 0x80 | interlace | bits))
        out.write(table)
        out.write(lzw)

        self._prev = rgb.copy()  # the caller may reuse its frame buffer
        self._count += 1
        self._elapsed_cs = end_cs

    def close(self):
        """Finish the file and move it onto its final name. Returns the path."""
        if self._file is None:
            return self.path
        f, self._file = self._file, None
        if self._count == 0:
            f.abort()
            raise ValueError(f"no frames were written to {self.path}")
        f.file.write(b"\x3b")
        self._prev = None
        return f.commit()

    def abort(self):
        """Drop the partial file; the final name is left untouched."""
        if self._file is not None:
            self._file.abort()
            self._file = None
        self._prev = None


def _changed_box(prev, cur):
    """(x0, y0, x1, y1) bounding the pixels that differ, or None when the frames are equal.
    Frames are (h, w) indices or (h, w, 3) colours."""
    h, w = cur.shape[:2]
    diff = (prev != cur).reshape(h, -1)  # rows of w * channels: reductions over long runs
    rows = np.flatnonzero(diff.any(axis=1))
    if rows.size == 0:
        return None
    cols = diff[rows[0] : rows[-1] + 1].any(axis=0)
    if cur.ndim == 3:
        cols = cols.reshape(w, -1).any(axis=1)
    cols = np.flatnonzero(cols)
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


class _PaletteMap:
    """A fixed palette and the mapping of RGB frames onto it (Pillow's nearest-colour search,
    no dither)."""

    def __init__(self, palette):
        pal = np.asarray(palette, dtype=np.uint8).reshape(-1, 3)
        if not 1 <= len(pal) <= 256:
            raise ValueError(f"a GIF palette has 1 to 256 colours, got {len(pal)}")
        # 256 entries, so the nearest-colour search never lands on an entry beyond the table.
        pal = np.concatenate([pal, np.repeat(pal[:1], 256 - len(pal), axis=0)])
        self.table = pal.tobytes()
        self._image = Image.new("P", (1, 1))
        self._image.putpalette(self.table)

    def indices(self, rgb):
        q = Image.fromarray(rgb).quantize(palette=self._image, dither=Image.Dither.NONE)
        return np.asarray(q, dtype=np.uint8)


def fixed_palette(colors, *, keep=(), size=256):
    """A palette for pictures made of `colors` ((N, 3) uint8 swatch, repeated colours weigh
    more): the colours in `keep` exactly (backgrounds, black), the rest from Pillow's octree
    of the swatch. Returns (size, 3) uint8."""
    keep = np.asarray(keep, dtype=np.uint8).reshape(-1, 3)
    keep = np.unique(keep, axis=0) if len(keep) else keep
    swatch = np.asarray(colors, dtype=np.uint8).reshape(1, -1, 3)
    n = max(1, size - len(keep))
    q = Image.fromarray(swatch).quantize(n, method=Image.Quantize.FASTOCTREE,
                                         dither=Image.Dither.NONE)
    used = np.unique(np.asarray(q))
    rest = np.asarray(q.getpalette()[: 3 * n], dtype=np.uint8).reshape(-1, 3)[used[used < n]]
    pal = np.concatenate([keep, rest])[:size]
    if len(pal) < size:  # unused entries: repeat the first colour
        pal = np.concatenate([pal, np.repeat(pal[:1], size - len(pal), axis=0)])
    return pal


def _quantize(rgb):
    """(indices uint8 (h, w), palette bytes): exact if <= 256 colours, else octree, no dither."""
    pil = Image.fromarray(rgb)
    colors = pil.getcolors(256)
    if colors is not None:
        keys = np.array(
            sorted((c[0] << 16) | (c[1] << 8) | c[2] for _, c in colors), dtype=np.uint32
        )
        packed = (
            (rgb[..., 0].astype(np.uint32) << 16)
            | (rgb[..., 1].astype(np.uint32) << 8)
            | rgb[..., 2].astype(np.uint32)
        )
        idx = np.searchsorted(keys, packed).astype(np.uint8)
        pal = np.stack([(keys >> 16) & 255, (keys >> 8) & 255, keys & 255], axis=1)
        return idx, pal.astype(np.uint8).tobytes()
    # Fast octree: ~3 ms for 512x512 and within a couple of levels of the source on smooth
    # gradients; median cut is ~20x slower with worse outliers.
    q = pil.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    pal = q.getpalette()[: 3 * 256]
    return np.asarray(q, dtype=np.uint8), bytes(pal)


def _encode_indices(idx, palette):
    """LZW-encode one indexed frame with Pillow's GIF encoder and take its pieces apart.

    Returns (colour table bytes padded to 2^(bits+1) entries, bits, interlace flag, LZW data with
    its code-size byte and sub-blocks): the parts a frame of a multi-frame GIF needs.
    """
    h, w = idx.shape
    pil = Image.frombytes("P", (w, h), np.ascontiguousarray(idx, dtype=np.uint8).tobytes())
    pil.putpalette(palette)
    buf = io.BytesIO()
    pil.save(buf, format="GIF", interlace=False, optimize=False)
    return _split_single_gif(buf.getvalue())


def _split_single_gif(data):
    if data[:6] not in (b"GIF87a", b"GIF89a"):
        raise RuntimeError("Pillow produced something that is not a GIF")
    flags = data[10]
    pos = 13
    gct, gbits = b"", flags & 7
    if flags & 0x80:
        size = 3 << ((flags & 7) + 1)
        gct = data[pos : pos + size]
        pos += size
    while pos < len(data):
        block = data[pos]
        if block == 0x21:  # extension: label, then sub-blocks up to a zero length
            pos += 2
            pos = _skip_sub_blocks(data, pos)
        elif block == 0x2C:
            iflags = data[pos + 9]
            pos += 10
            if iflags & 0x80:
                size = 3 << ((iflags & 7) + 1)
                table, bits = data[pos : pos + size], iflags & 7
                pos += size
            else:
                table, bits = gct, gbits
            start = pos
            pos = _skip_sub_blocks(data, pos + 1)  # +1: the LZW minimum code size byte
            return table, bits, iflags & 0x40, data[start:pos]
        else:
            break
    raise RuntimeError("no image found in Pillow's GIF output")


def _skip_sub_blocks(data, pos):
    while True:
        n = data[pos]
        pos += 1 + n
        if n == 0:
            return pos


def write_gif(path, frames, fps, *, loop=0):
    """Write frames (an iterable of uint8 images) as a looping GIF at `fps`. Returns the path."""
    return GifWriter(path, fps, loop=loop).write_all(frames)


class Mp4Writer(_Writer):
    """Streaming H.264 MP4 writer (needs imageio-ffmpeg); same interface as GifWriter."""

    def __init__(self, path, fps, *, crf=18):
        try:
            import imageio.v2 as iio2
            import imageio_ffmpeg  # noqa: F401 - only checks it is installed
        except ImportError:
            raise RuntimeError(MP4_MISSING) from None
        self._open(path, fps)
        # ffmpeg writes the file itself, by name.
        self._file.file.close()
        self._writer = iio2.get_writer(
            str(self._file.tmp),
            format="FFMPEG",
            mode="I",
            fps=self.fps,
            codec="libx264",
            pixelformat="yuv420p",
            macro_block_size=1,
            quality=None,
            output_params=["-crf", str(int(crf))],
            ffmpeg_log_level="error",
        )
        self._shape = None
        self._count = 0

    @property
    def frames_written(self):
        return self._count

    @property
    def duration_s(self):
        return self._count / self.fps

    def append(self, frame):
        if self._writer is None:
            raise ValueError("Mp4Writer is closed")
        rgb = _as_rgb_frame(frame)
        if self._shape is None:
            self._shape = rgb.shape
        elif rgb.shape != self._shape:
            raise ValueError(f"frame {self._count} has shape {rgb.shape}, the first {self._shape}")
        # yuv420p stores colour at half resolution, so both sides must be even.
        h, w = rgb.shape[:2]
        if h % 2 or w % 2:
            rgb = np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        self._writer.append_data(rgb)
        self._count += 1

    def close(self):
        if self._writer is None:
            return self.path
        writer, self._writer = self._writer, None
        try:
            writer.close()
        except BaseException:
            self._file.abort()
            raise
        if self._count == 0:
            self._file.abort()
            raise ValueError(f"no frames were written to {self.path}")
        return self._file.commit()

    def abort(self):
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()
            finally:
                self._file.abort()


def write_mp4(path, frames, fps, *, crf=18):
    """Write frames as an H.264 MP4 (needs imageio-ffmpeg). Returns the path."""
    return Mp4Writer(path, fps, crf=crf).write_all(frames)


class AnimationWriter(_Writer):
    """Streaming animation writer whose format follows the file suffix: .gif or .mp4."""

    _KINDS = {".gif": GifWriter, ".mp4": Mp4Writer}

    def __init__(self, path, fps, *, palette=None):
        """`palette`: a fixed GIF palette (GifWriter); MP4 ignores it."""
        suffix = Path(path).suffix.lower()
        kind = self._KINDS.get(suffix)
        if kind is None:
            raise ValueError(f"animation format {suffix!r} is not one of .gif, .mp4")
        self._w = kind(path, fps, palette=palette) if kind is GifWriter else kind(path, fps)
        self.path = self._w.path
        self.fps = self._w.fps

    @property
    def frames_written(self):
        return self._w.frames_written

    @property
    def duration_s(self):
        return self._w.duration_s

    def append(self, frame):
        self._w.append(frame)

    def close(self):
        return self._w.close()

    def abort(self):
        self._w.abort()

