"""`taichi-pbf stream`: simulate a config and play its LED frames live over DDP."""

from __future__ import annotations

from . import resources
from .errors import SimulationError
from .netout import DdpSender, TolerantSender, ddp_payload, ddp_target, play
from .run import frames, led_stage
from .solver import Simulation


def stream(cfg, address: str, *, order: str = "wire", loop: bool = False) -> dict:
    """Simulate `cfg` and play its LED frames live over DDP to `address` (HOST[:PORT]) at
    render.fps. WLED applies its own colour order, so the payload is RGB: in wire order (WLED
    set up as a plain strip) or logical row-major order (WLED set up as a 2D matrix)."""
    host, port = ddp_target(address)  # checked and resolved before anything is simulated
    resources.check_run([cfg], None, previews=False)
    with DdpSender(host, port) as raw:
        sender = TolerantSender(raw)  # a receiver that is gone does not end the stream
        while True:
            sim, stages = Simulation(cfg, checked=True), [led_stage(cfg)]
            clock = {"simulate": 0.0, "readback": 0.0, "leds": 0.0}
            leds = (_alive(per[0], sim).led for per in frames([cfg], sim, stages, clock))
            stats = play(leds, cfg.render.fps, sender,
                         payload=lambda fr: ddp_payload(fr, order=order))
            stats["failed"] = sender.failed
            if not loop:
                return stats


def _alive(fr, sim):
    if fr is None:
        raise SimulationError(sim.failure(0))
    return fr
