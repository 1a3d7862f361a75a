"""`taichi-pbf stream`: simulate a config and play its LED frames live over DDP (ddp.py).

The rest of taichi_pbf.leds is pure numpy; this module drives the simulation, which it imports
only when a stream starts."""

from __future__ import annotations

from ..errors import ConfigError, SimulationError
from .ddp import DDP_PORT, DdpSender, ddp_payload, play


def parse_address(address: str) -> tuple[str, int]:
    """HOST[:PORT] -> (host, port); the port defaults to DDP's 4048."""
    host, _, port = address.rpartition(":") if ":" in address else (address, "", "")
    try:
        return host, int(port) if port else DDP_PORT
    except ValueError:
        raise ConfigError(f"--ddp: {address!r} is not HOST[:PORT]") from None


def stream(cfg, address: str, *, order: str = "wire", loop: bool = False) -> dict:
    """Simulate `cfg` and play its LED frames live over DDP to `address` (HOST[:PORT]) at
    render.fps. WLED applies its own colour order, so the payload is RGB: in wire order (WLED
    set up as a plain strip) or logical row-major order (WLED set up as a 2D matrix)."""
    from ..run import frames, led_stage
    from ..solver import Simulation

    host, port = parse_address(address)
    with DdpSender(host, port) as sender:
        while True:
            sim, stages = Simulation(cfg), [led_stage(cfg)]
            clock = {"simulate": 0.0, "readback": 0.0, "leds": 0.0}
            leds = (_alive(per[0], sim).led for per in frames([cfg], sim, stages, clock))
            stats = play(leds, cfg.render.fps, sender,
                         payload=lambda fr: ddp_payload(fr, order=order))
            if not loop:
                return stats


def _alive(fr, sim):
    if fr is None:
        raise SimulationError(sim.failure(0))
    return fr
