"""The Picture button's still: the current live frame drawn by `previews.Pictures`, the one
function that draws a frame, as `taichi-pbf run`'s preview.png is drawn."""

from __future__ import annotations

import io

from ..previews import Pictures


class Snapshots:
    """PNG bytes of live frames; the Pictures are rebuilt when the config or stage changes (a
    tuned value)."""

    def __init__(self):
        self._for = (None, None)  # the (cfg, stage) the Pictures were made for, held
        self._pictures: Pictures | None = None

    def png(self, fr, cfg, stage) -> bytes:
        from PIL import Image

        if self._for[0] is not cfg or self._for[1] is not stage:
            self._pictures = Pictures(cfg, stage)
            self._for = (cfg, stage)
        _, _, both = self._pictures.draw(fr.positions, fr.velocities, fr.t, fr.gravity, fr.led,
                                         fr.sim_frame)
        buf = io.BytesIO()
        Image.fromarray(both).save(buf, format="PNG")
        return buf.getvalue()


__all__ = ["Snapshots"]
