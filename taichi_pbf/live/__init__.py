"""Live mode: the patch simulated in real time, tilted by hand (keys, a dial, a phone, a serial
or UDP accelerometer), shown in a browser and on a real LED matrix over DDP, tuned while it runs
and recorded as a run folder that `taichi-pbf run` replays bit for bit. docs/live.md."""

from .session import LiveFrame, LiveSession
from .tunables import TUNABLES

__all__ = ["LiveFrame", "LiveSession", "TUNABLES"]
