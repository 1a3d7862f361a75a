"""`taichi-pbf live`: the web server and the WebSocket around one `LiveSession`.

Threads: the driver (`driver.py`) steps the session against the wall clock and this server
encodes each shown frame; aiohttp serves the page and the WebSocket on an asyncio loop; an IMU
source, if any, reads on a thread of its own. The driver hands finished frames to the loop, and
each page's sender keeps only the newest one, so a slow browser drops frames instead of slowing
the simulation. The tunables are `tunables.py`'s, the Picture is `snapshot.py`'s, who may connect
is `access.py`'s and what a message may say is `commands.py`'s.

Fair sharing is `limits.py`'s: budgets per connection and per address, record and reset once a
second. A page's text messages wait in a short queue (the status only ever as its latest), so a
slow page costs memory for a few messages only.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import ssl
import threading
from collections import deque
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from aiohttp import WSMsgType, web

from ..config import Config
from ..errors import ConfigError
from ..netout import ddp_target
from . import limits, protocol
from .access import Access, beyond_loopback, shown
from .commands import BadMessage, Parser
from .driver import Driver, log
from .session import LiveSession
from .snapshot import Snapshots
from .tunables import TUNABLES, tunable_specs, value

STATIC = Path(__file__).parent / "static"
STATUS_S = 1.0
MAX_WS_BYTES = 1 << 20  # aiohttp closes beyond this; commands.MAX_MESSAGE_BYTES answers below


@dataclass(eq=False)  # one per open page, told apart by identity
class Client:
    ws: web.WebSocketResponse
    remote: str = ""
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    latest: bytes | None = None
    texts: deque = field(default_factory=lambda: deque(maxlen=limits.TEXTS_QUEUED))
    status_due: bool = False
    sent: int = 0
    inbound: limits.Inbound = field(default_factory=limits.Inbound)

    def queue(self, message: dict) -> None:
        self.texts.append(json.dumps(message))
        self.wake.set()


class LiveServer:
    """The page, the WebSocket, DDP output and the driver around one `LiveSession`."""

    def __init__(self, session: LiveSession, *, host: str = "127.0.0.1", port: int = 8000,
                 ddp: str | None = None, ddp_order: str = "wire", cert: str | None = None,
                 key: str | None = None, record: str | None = None, imu: str | None = None,
                 takes_dir: str | Path = Path("runs") / "live", quiet: bool = False,
                 token: str | None = None):
        """`record`: a take starts at once into this folder (later takes: DIR-2, DIR-3, ...);
        `takes_dir`: where the page's Record button puts takes otherwise; `token`: the token
        when one is needed (access.py; default: a fresh random one)."""
        self.session, self.host, self.port = session, host, port
        self.ddp_order, self.quiet = ddp_order, quiet
        self.ssl = _ssl_context(cert, key)
        self.scheme = "https" if self.ssl else "http"
        self.access = Access(host, self.scheme, token)
        self.parser = Parser(session.cfg.sim.box)
        self.record_dir = Path(record) if record else None
        self.takes_dir = Path(takes_dir)
        self.takes = 0
        self.clients: set[Client] = set()
        self.loop: asyncio.AbstractEventLoop | None = None
        self.runner: web.AppRunner | None = None
        self.driver: Driver | None = None
        self._status_task: asyncio.Task | None = None
        self.imu = None
        self.imu_text = imu
        self.ddp = None
        self.ddp_errors = 0
        self.grid = protocol.grid_shape(session.cfg.sim.box)
        self.last_frame = None
        self.url = ""
        self.snapshots = Snapshots()
        self._snapshot_lock: asyncio.Lock | None = None
        self._snapshot_png: tuple | None = None  # (frame, png) of the last one drawn
        self.once = limits.Once()
        self.addresses = limits.Addresses()
        self.requests = limits.Requests()
        self.refused = 0
        self._hello_text: tuple | None = None  # (config, its hello as sent)
        if ddp:
            from ..netout.ddp import DdpSender

            self.ddp_address = ddp_target(ddp)
            self.ddp = DdpSender(*self.ddp_address)
        session.on_notice = self._notice
        session.on_revert = self._reverted

    @property
    def token(self) -> str | None:
        return self.access.token

    # --- lifecycle ---------------------------------------------------------------------------

    async def start(self) -> str:
        """Bind the page, start the driver (and IMU); returns the page's URL (with the token
        when one is needed)."""
        self.loop = asyncio.get_running_loop()
        self._snapshot_lock = asyncio.Lock()
        app = web.Application(middlewares=[self._guard])
        app.on_response_prepare.append(self._headers)
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._websocket)
        app.router.add_get("/snapshot.png", self._snapshot)
        app.router.add_static("/static/", STATIC)
        self.runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self.runner.setup()
        site = web.TCPSite(self.runner, self.host, self.port, ssl_context=self.ssl)
        try:
            await site.start()
        except OSError as err:
            await self.runner.cleanup()
            raise ConfigError(f"--port {self.port}: cannot listen on {self.host}:{self.port}: "
                              f"{err.strerror or err} (another server there? pick another "
                              "--port)") from None
        port = self.runner.addresses[0][1]  # the real one when --port 0
        self.access.set_port(port)
        name = "127.0.0.1" if self.host in ("", "0.0.0.0", "::") else self.host
        if ":" in name:
            name = f"[{name}]"
        self.url = f"{self.scheme}://{name}:{port}/"
        if self.token:
            self.url += f"?token={self.token}"
        if self.imu_text:
            self._open_imu()
        if self.record_dir is not None:
            self.toggle_record(force=True)
        self.driver = Driver(self.session, self._publish).start()
        self._status_task = asyncio.create_task(self._status_loop())
        return self.url

    def _open_imu(self) -> None:
        from .imu import ImuUnavailable, open_imu

        try:
            self.imu = open_imu(self.imu_text, self.session.cfg,
                                lambda gx, gy: self.session.set_tilt(gx, gy, "imu"),
                                notify=self.session.notice, token=self.access.token)
        except ImuUnavailable as err:
            log(f"IMU {self.imu_text}: {err}; running without it (tilt with the page)")

    async def _status_loop(self) -> None:
        """Tell the pages the status now and then (an IMU's tilt source, recording state)."""
        while True:
            await asyncio.sleep(STATUS_S)
            self._broadcast_status()

    async def stop(self) -> None:
        if self._status_task:
            self._status_task.cancel()
        if self.driver:
            await asyncio.get_running_loop().run_in_executor(None, self.driver.stop)
        if self.imu:
            self.imu.stop()
        self.session.stop_recording()  # its notice names the replay command
        for c in list(self.clients):
            await c.ws.close()
        if self.runner:
            await self.runner.cleanup()
        if self.ddp:
            self.ddp.close()

    # --- frames out --------------------------------------------------------------------------

    def _publish(self, fr, driver: Driver) -> None:
        """Driver thread: DDP out, encode once, hand the bytes to every page."""
        self.last_frame = fr
        if self.ddp:
            self._send_ddp(fr)
        if not self.clients or self.loop is None:
            return
        data = protocol.encode_frame(fr, self.session.stage, self.session.cfg, self.grid,
                                     sim_fps=driver.sim_fps, cpu=driver.cpu)
        with contextlib.suppress(RuntimeError):  # the loop closed under us: shutting down
            self.loop.call_soon_threadsafe(self._fan_out, data)

    def _send_ddp(self, fr) -> None:
        from ..netout.ddp import ddp_payload

        try:
            self.ddp.send_frame(ddp_payload(fr.led, order=self.ddp_order))
        except OSError as err:
            self.ddp_errors += 1
            if self.ddp_errors == 1 or self.ddp_errors % 600 == 0:
                log(f"--ddp {self.ddp_address[0]}:{self.ddp_address[1]}: cannot send "
                    f"({err.strerror or err}); still trying ({self.ddp_errors} frames lost)")

    def _fan_out(self, data: bytes) -> None:
        for c in self.clients:
            c.latest = data
            c.wake.set()

    def _notice(self, text: str) -> None:
        """Any thread: one line on stderr, and the pages hear of it."""
        if not self.quiet:
            log(text)
        self._soon(self._broadcast, {"type": "notice", "text": text})
        self._soon(self._broadcast_status)

    def _reverted(self, key: str, value, why: str) -> None:
        """Any thread: a tuned value went back (session._diverged); the pages are told."""
        self._soon(self._broadcast, {"type": "reverted", "key": key, "value": value,
                                     "why": why})

    def _soon(self, fn, *args) -> None:
        if self.loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop has closed: shutting down
                self.loop.call_soon_threadsafe(fn, *args)

    def _broadcast(self, message: dict) -> None:
        for c in self.clients:
            c.queue(message)

    def _broadcast_status(self) -> None:
        for c in self.clients:  # each page gets the latest status once, however many changed
            c.status_due = True
            c.wake.set()

    # --- HTTP --------------------------------------------------------------------------------

    @web.middleware
    async def _guard(self, request, handler):
        """The address's request budget (limits.Requests: else 429), then the Host allow-list
        and token on every request (access.py: else 403); one line for either."""
        wait = self.requests.admit(str(request.remote))
        if wait is not None:
            return self._too_many(request, wait)
        why = self.access.refusal(request)
        if why is not None:
            return self._refuse(request, why)
        return await handler(request)

    def _refuse(self, request, why: str):
        self.refused += 1
        say, quiet = self.access.should_log(why.split(" ", 1)[0], request.remote)
        if say and not self.quiet:
            more = f" ({quiet} more like it refused)" if quiet else ""
            log(f"refused {request.method} {shown(request.path, 60)} from {request.remote}: "
                f"{why}{more}")
        return web.Response(status=403, text=f"403 Forbidden: {why}\n")

    def _too_many(self, request, wait: float):
        say, quiet = self.access.should_log("rate", request.remote)
        if say and not self.quiet:
            more = f" ({quiet} more like it refused)" if quiet else ""
            log(f"refused {request.method} {shown(request.path, 60)} from {request.remote}: "
                f"more than {self.requests.rate:g} requests a second{more}")
        return web.Response(status=429, headers={"Retry-After": self.requests.retry_after(wait)},
                            text=f"429 Too Many Requests: at most {self.requests.rate:g} "
                                 f"a second from one address ({self.requests.burst:g} in a "
                                 "burst)\n")

    async def _headers(self, request, response) -> None:
        for k, v in self.access.headers(request).items():
            response.headers.setdefault(k, v)

    async def _index(self, request):
        response = web.FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})
        if self.token and self.access.token_ok(request):  # the page's later requests carry it
            response.set_cookie(self.access.cookie, self.token, httponly=True,
                                samesite="Strict", secure=self.scheme == "https")
        return response

    async def _snapshot(self, request):
        """The current frame drawn by the renderer, as `taichi-pbf run`'s preview.png is: one
        drawing at a time, and one per frame however many ask."""
        async with self._snapshot_lock:
            fr = self.last_frame
            if fr is None:
                raise web.HTTPServiceUnavailable(text="no frame yet")
            if self._snapshot_png is None or self._snapshot_png[0] is not fr:
                s = self.session
                png = await asyncio.get_running_loop().run_in_executor(
                    None, self.snapshots.png, fr, s.cfg, s.stage)
                self._snapshot_png = (fr, png)
            return web.Response(body=self._snapshot_png[1], content_type="image/png")

    async def _websocket(self, request):
        why = self.access.origin_refusal(request)
        if why is not None:
            return self._refuse(request, why)
        if len(self.clients) >= limits.MAX_CLIENTS:
            raise web.HTTPServiceUnavailable(
                text=f"{limits.MAX_CLIENTS} pages are open, the most")
        remote = str(request.remote)
        busy = self.addresses.refusal(remote)
        if busy:
            return web.Response(status=429, text=f"429 Too Many Requests: {busy}\n")
        # autoping off: a client's pings count against its budget like any message.
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_WS_BYTES, autoping=False)
        await ws.prepare(request)
        client = Client(ws, remote=remote)
        self.clients.add(client)
        if not self.quiet:
            log(f"page connected from {request.remote} ({len(self.clients)} open)")
        sender = asyncio.create_task(self._sender(client))
        try:
            await ws.send_str(self.hello_text())
            await ws.send_str(json.dumps(self.status()))
            async for msg in ws:
                if msg.type in (WSMsgType.TEXT, WSMsgType.BINARY, WSMsgType.PING):
                    admitted, told = client.inbound.admit(len(msg.data))
                    if told:
                        client.queue({"type": "error", "text": told})
                    if not admitted:
                        if client.inbound.flooding:
                            self.addresses.flooded(remote)
                            log(f"closed the page from {client.remote}: it flooded (more than "
                                f"{limits.FLOOD_DROPS} messages over its budget in "
                                f"{limits.FLOOD_WINDOW_S:g} s); no new connection from there "
                                f"for {limits.FLOOD_PENALTY_S:g} s")
                            await ws.close(code=1008, message=b"flooding")
                            break
                        continue
                    if msg.type == WSMsgType.PING:
                        await ws.pong(msg.data)
                        continue
                    reply = self.handle(msg.data, client)
                    if reply:
                        client.queue(reply)
                elif msg.type == WSMsgType.ERROR:
                    break
        except ConnectionError:
            pass
        finally:
            self.clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                await sender
            if not self.quiet:
                log(f"page closed ({len(self.clients)} open); the simulation runs on")
        return ws

    async def _sender(self, client: Client) -> None:
        while not client.ws.closed:
            await client.wake.wait()
            client.wake.clear()
            try:
                while client.texts:
                    await client.ws.send_str(client.texts.popleft())
                if client.status_due:
                    client.status_due = False
                    await client.ws.send_str(json.dumps(self.status()))
                data, client.latest = client.latest, None
                if data is not None:
                    await client.ws.send_bytes(data)
                    client.sent += 1
            except ConnectionError:
                return

    # --- commands from the page --------------------------------------------------------------

    def handle(self, text, client: Client | None = None) -> dict | None:
        """One message from a page, inside one error boundary: the reply for that page (an
        error line, a pong) or None. Nothing a message holds reaches the session unchecked,
        and nothing it does raises out of here."""
        try:
            command = self.parser.parse(text)
            error = self._do(command.cmd, command.args)
        except BadMessage as err:
            error = str(err)
        except Exception as err:  # a bug, not the client's fault: one line each way
            log(f"internal error handling a message: {type(err).__name__}: {shown(err)}")
            error = f"internal error: {type(err).__name__}"
        if error is None:
            return None
        if error == "pong":
            return {"type": "pong"}
        return {"type": "error", "text": error.replace("\n", " ")}

    def _do(self, cmd: str, args: dict) -> str | None:
        s = self.session
        if cmd == "ping":
            return "pong"
        if cmd == "tilt":
            s.set_tilt(args["gx"], args["gy"], args["source"])
            return None
        if cmd == "push":
            return s.push(args["x"], args["y"], pull=args["pull"])
        if cmd == "set":
            err = s.tune(args["key"], args["value"])
            if err is None:
                self._broadcast_status()
            return err
        if cmd == "record":
            return self.toggle_record()
        if cmd == "reset":
            wait = self.once.wait("reset")
            if wait:
                return f"reset: at most once a second; again in {wait:.1f} s"
            s.reset()
            self._broadcast_status()
            return None
        raise AssertionError(cmd)

    def toggle_record(self, force: bool = False) -> str | None:
        """Start a take, or stop the one running; None, or why not."""
        if not force:
            wait = self.once.wait("record")
            if wait:
                return f"record: at most once a second; again in {wait:.1f} s"
        s = self.session
        error = None
        if s.recording is not None:
            s.stop_recording()
        else:
            error = s.start_recording(self._next_take_dir())
            if error is None:
                s.notice(f"recording to {s.recording} (a parameter change or reset ends the "
                         "take)")
            else:
                self.takes -= 1
        if self.loop is not None:
            self._broadcast_status()
        return error

    def _next_take_dir(self) -> Path:
        self.takes += 1
        if self.record_dir is not None:
            base = self.record_dir
            out = base if self.takes == 1 else base.with_name(f"{base.name}-{self.takes}")
        else:
            stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
            out = self.takes_dir / f"{self.session.cfg.name}-{stamp}"
        n = 1
        while out.exists() and any(out.iterdir()):  # never overwrite an earlier take
            n += 1
            out = out.with_name(f"{out.name.rsplit('~', 1)[0]}~{n}")
        return out

    # --- what the page is told ---------------------------------------------------------------

    def hello_text(self) -> str:
        """hello() as JSON, made once per config (a page that reconnects costs little)."""
        cfg = self.session.cfg
        if self._hello_text is None or self._hello_text[0] is not cfg:
            self._hello_text = (cfg, json.dumps(self.hello()))
        return self._hello_text[1]

    def hello(self) -> dict:
        s = self.session
        cfg = s.cfg
        return {"type": "hello", "config": cfg.name, "box": list(cfg.sim.box),
                "fps": s.fps, "dt": s.dt,
                "leds": {"width": cfg.leds.width, "height": cfg.leds.height,
                         "mask": s.stage.unorient(s.stage.mask).astype(int).tolist(),
                         "count": s.stage.count},
                "render": {"led_dot": cfg.render.led_dot, "led_glow": cfg.render.led_glow,
                           "led_as_light": cfg.render.led_as_light, "deep_density": 1.3},
                "obstacles": [o.to_dict() for o in cfg.scene.obstacles],
                "grid": list(self.grid), "density_scale": protocol.DENSITY_SCALE,
                "colors": protocol.color_tables(), "tunables": tunable_specs(cfg),
                "imu": self.imu_text, "ddp": ":".join(map(str, self.ddp_address))
                if self.ddp else None}

    def status(self) -> dict:
        s = self.session
        values = {k: value(s.cfg, k) for k in TUNABLES}
        return {"type": "status", "values": values,
                "recording": str(s.recording) if s.recording else None,
                "recordings": [str(p) for p in s.recordings[-5:]],
                "battery_mah": s.cfg.leds.battery_mah, "voltage": s.cfg.leds.voltage,
                "tilt_source": s.tilt_source}


def _ssl_context(cert: str | None, key: str | None):
    if not cert and not key:
        return None
    if not (cert and key):
        raise ConfigError("--cert and --key go together: a certificate (PEM) and its key")
    for flag, path in (("--cert", cert), ("--key", key)):
        if not os.path.isfile(path):
            raise ConfigError(f"{flag}: {path}: no such file")
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    try:
        ctx.load_cert_chain(cert, key)
    except (ssl.SSLError, OSError) as err:
        raise ConfigError(f"--cert {cert} / --key {key}: not a usable PEM certificate and key "
                          f"({err.reason if hasattr(err, 'reason') else err})") from None
    return ctx


# --- running it --------------------------------------------------------------------------------


class Background:
    """A LiveServer on an event loop in a thread of its own (tests, benchmarks)."""

    def __init__(self, server: LiveServer):
        self.server = server
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, name="live-server",
                                        daemon=True)

    def __enter__(self) -> Background:
        self._thread.start()
        self.url = asyncio.run_coroutine_threadsafe(self.server.start(), self.loop).result(30)
        return self

    def __exit__(self, *exc) -> None:
        asyncio.run_coroutine_threadsafe(self.server.stop(), self.loop).result(30)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5)
        self.loop.close()


def network_warnings(host: str, imu: str | None = None) -> list[str]:
    """The warnings said once at start: one when the page's port is open beyond this machine
    (`host` not a loopback address), one when the UDP IMU port is."""
    out = []
    if beyond_loopback(host):
        out.append(f"warning: open to the network on {host}: anyone on this LAN can reach the "
                   "port (the token keeps them out, and each address gets at most "
                   f"{limits.REQUESTS_PER_S:g} requests a second; use a network you trust). "
                   "Other devices use this computer's address instead of 127.0.0.1, with the "
                   "same ?token=")
    if imu and imu.startswith("udp:"):
        from .imu import parse_source

        _, udp_host, port = parse_source(imu)
        if beyond_loopback(udp_host):
            out.append(f"warning: the IMU's UDP port {udp_host}:{port} is open to the "
                       "network: datagrams without the token printed above are dropped")
    return out


def main(cfg: Config, args) -> int:
    """The `taichi-pbf live` command: `cfg` loaded by cli.py, the rest of its argparse
    namespace in `args`."""
    # Bad input is exit 2 before the simulation starts.
    if args.imu:
        from .imu import parse_source

        parse_source(args.imu)
    if args.ddp:
        ddp_target(args.ddp)
    _ssl_context(args.cert, args.key)
    server = LiveServer(LiveSession(cfg), host=args.host, port=args.port, ddp=args.ddp,
                        ddp_order=args.order, cert=args.cert, key=args.key, record=args.record,
                        imu=args.imu)

    async def serve():
        url = await server.start()
        log(f"{url} ({cfg.name}: {cfg.render.fps:g} fps; Ctrl-C to stop)")
        if server.token:
            log("this URL holds the session's token: every page and connection needs it "
                "(docs/live.md, Security)")
        for line in network_warnings(args.host, args.imu):
            log(line)
        if server.ddp:
            log(f"LED frames to {server.ddp_address[0]}:{server.ddp_address[1]} over DDP")
        done = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):  # either ends a take cleanly, written
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, done.set)
        try:
            await done.wait()
        finally:
            await server.stop()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:
        pass
    return 0


__all__ = ["Background", "LiveServer", "main", "network_warnings"]
