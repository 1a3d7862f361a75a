"""What goes over the WebSocket.

Server -> page, binary, one message per shown frame (little-endian):

    offset  type   field
    0       u8     kind: 1 = frame
    1       u8     flags: bit 0 recording, bit 1 current limited
    2       u16    LED columns W
    4       u16    LED rows H
    6       u16    density grid columns GW
    8       u16    density grid rows GH
    10      u16    lit LEDs
    12      u32    frame number (since the session began)
    16      f32    simulated time of the current simulation, s
    20      f32    gravity x, sim units/s^2 (y-up)
    24      f32    gravity y
    28      f32    LED current, mA (after the limit)
    32      f32    simulated frames per wall-clock second (the driver's recent rate)
    36      f32    the server process's CPU use, in cores
    40      H*W*3  LED RGB bytes, upright (as the previews show them), absent LEDs 0
    ...     GH*GW  density, rho/rho0 * DENSITY_SCALE clipped to 255, row 0 = top

about 4 kB for the 8 x 8 patch with a 64 x 64 grid. Server -> page text messages are JSON:
`hello` (once: the config, the tunables, colour tables), `status` (tuned values, recording,
notices), `notice`, `error` (one line: what was wrong with a message), `reverted` (a tuned
value the solver diverged with went back), `pong`. Page -> server text messages are JSON
commands, declared and checked in `commands.py` and carried out by `LiveServer.handle` in
`server.py`.
"""

from __future__ import annotations

import struct

import numpy as np

import render

from .. import sampler

KIND_FRAME = 1
FLAG_RECORDING, FLAG_LIMITED = 1, 2
HEADER = struct.Struct("<BBHHHHHIffffff")
DENSITY_SCALE = 100.0  # density byte per rest density: 0 .. 2.55 rho0 in steps of 0.01
GRID_MAX = 64  # density samples along the longer side of the box


def grid_shape(box) -> tuple[int, int]:
    """(rows, cols) of the density grid sent for a (w, h) box."""
    return render.field_shape(tuple(box), GRID_MAX)


def density_bytes(positions, cfg, shape) -> bytes:
    rho = sampler.density_grid(positions, tuple(cfg.sim.box), shape, h=cfg.sim.h,
                               mass=cfg.sim.mass, rest_density=cfg.sim.rest_density)
    return np.clip(rho * DENSITY_SCALE + 0.5, 0, 255).astype(np.uint8).tobytes()


def encode_frame(fr, stage, cfg, shape, *, sim_fps: float, cpu: float) -> bytes:
    """The binary message of LiveFrame `fr` (see the module docstring)."""
    rgb = np.ascontiguousarray(stage.unorient(fr.led.rgb), np.uint8)
    h, w = rgb.shape[:2]
    flags = (FLAG_RECORDING if fr.recording else 0) | (FLAG_LIMITED if fr.led.scale < 1 else 0)
    head = HEADER.pack(KIND_FRAME, flags, w, h, shape[1], shape[0], int(fr.led.lit),
                       fr.index & 0xFFFFFFFF, fr.t, float(fr.gravity[0]), float(fr.gravity[1]),
                       float(fr.led.current_ma), sim_fps, cpu)
    return head + rgb.tobytes() + density_bytes(fr.positions, cfg, shape)


def decode_frame(data: bytes) -> dict:
    """The fields of a frame message (for tests and other clients)."""
    (kind, flags, w, h, gw, gh, lit, index, t, gx, gy, ma, sim_fps,
     cpu) = HEADER.unpack_from(data)
    if kind != KIND_FRAME:
        raise ValueError(f"not a frame message (kind {kind})")
    off = HEADER.size
    rgb = np.frombuffer(data, np.uint8, h * w * 3, off).reshape(h, w, 3)
    off += h * w * 3
    grid = np.frombuffer(data, np.uint8, gh * gw, off).reshape(gh, gw)
    return {"flags": flags, "recording": bool(flags & FLAG_RECORDING), "lit": lit,
            "frame": index, "t": t, "gravity": (gx, gy), "current_ma": ma, "sim_fps": sim_fps,
            "cpu": cpu, "rgb": rgb, "density": grid.astype(np.float32) / DENSITY_SCALE}


def color_tables() -> dict:
    """The renderer's colour tables, so the page draws what `render` would."""
    t = np.linspace(0.0, 1.0, 256)
    return {"water": np.asarray(render.water_colors(t), np.uint8).reshape(-1).tolist(),
            "light": np.asarray(render.light_to_srgb8(np.arange(256, dtype=np.uint8)),
                                np.uint8).tolist()}
