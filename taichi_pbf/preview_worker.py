"""A run's previews drawn and encoded in a process of their own, on the other core.

A run's frame loop (solver launches, LED stage, look metrics) is Python and numpy on one core,
and drawing the pictures and encoding the GIFs cost about as much again. On a thread of the same
process the encoder fights the frame loop for the GIL: beside it the look metrics and the LED
stage took 2.5-3x as long as alone, so the thread cost the default run more than it overlapped
(docs/performance.md). Here a run draws each drawn frame's field view itself and hands it with
the frame's LED colours to one worker process, which draws the rest (`previews.Views`, the same
code as in process), encodes the three GIFs and writes the files, atomically as ever: the two
halves cost about the same (docs/performance.md has the split's figures).

One worker per process, started when the first run with previews begins (its imports and the
views' palettes overlap the solver's compile) and serving every run of the process in turn; it
ends with its parent (end of input). It ignores Ctrl-C: the parent decides what happens to a
run's files (`abort` removes them), so an interrupted run leaves nothing half-written.

    views = RemoteViews(cfg, stage, out)   # previews.Views' surface: add, close, abort
"""

from __future__ import annotations

import atexit
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path
from types import SimpleNamespace

PROTOCOL = pickle.HIGHEST_PROTOCOL
READ_AHEAD = 16  # requests the worker holds read but not yet done
_worker: _Worker | None = None


class PreviewWorkerError(RuntimeError):
    """The preview worker ended or broke the protocol."""


class _Worker:
    def __init__(self):
        self.pid = os.getpid()
        self._stderr = tempfile.TemporaryFile()
        root = str(Path(__file__).resolve().parents[1])  # the worker imports this same tree
        code = ("import sys; sys.path.insert(0, sys.argv[1]); "
                "from taichi_pbf.preview_worker import serve; serve()")
        self.proc = subprocess.Popen([sys.executable, "-c", code, root], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self._stderr)
        _widen(self.proc.stdin)
        self._next = 0

    def alive(self) -> bool:
        return self.proc.poll() is None

    def send(self, msg) -> None:
        try:
            pickle.dump(msg, self.proc.stdin, protocol=PROTOCOL)
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise self._ended() from None

    def ask(self, msg):
        self.send(msg)
        try:
            status, value = pickle.load(self.proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError):
            raise self._ended() from None
        if status == "error":
            raise value
        return value

    def open(self, cfg, stage, out: Path) -> int:
        self._next += 1
        self.send(("open", self._next, cfg, stage, out))
        return self._next

    def _ended(self) -> PreviewWorkerError:
        code = self.proc.poll()
        self._stderr.seek(0)
        lines = self._stderr.read().decode(errors="replace").strip().splitlines()
        why = lines[-1] if lines else "no message"
        return PreviewWorkerError(f"the preview worker ended (exit code {code}): {why}")

    def stop(self) -> None:
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=30)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            self.proc.kill()


def _widen(pipe) -> None:
    """A pipe as wide as the system allows (Linux: 1 MiB against 64 KiB), so that a few frames
    fit in it and handing one over does not wait for the worker to read."""
    try:
        import fcntl

        with open("/proc/sys/fs/pipe-max-size") as f:
            fcntl.fcntl(pipe.fileno(), fcntl.F_SETPIPE_SZ, int(f.read()))
    except (ImportError, AttributeError, OSError, ValueError):
        pass  # not Linux, or not allowed: a narrow pipe only costs waiting


def worker() -> _Worker:
    """This process's preview worker, started if it is not running (a child process of a pool
    gets one of its own)."""
    global _worker
    if _worker is None or _worker.pid != os.getpid() or not _worker.alive():
        _worker = _Worker()
    return _worker


@atexit.register
def _stop():
    if _worker is not None and _worker.pid == os.getpid():
        _worker.stop()


class RemoteViews:
    """A run's views (previews.Views' surface: add, close, abort), split so that both sides
    take about as long: this process draws the field view (beside the solver, the LED stage
    and the look metrics), the worker the LED view and the composite, encodes the animations
    and writes the preview still."""

    def __init__(self, cfg, stage, out: Path):
        from .previews import Pictures

        self._worker = worker()
        self._out = Path(out)
        self._id = self._worker.open(cfg, stage, self._out)
        self._pictures = Pictures(cfg, stage)

    def add(self, fr) -> None:
        """Draw a frame's field view; the rest goes to the worker."""
        field_img = self._pictures.field(fr.positions, fr.velocities, fr.t, fr.gravity)
        self._worker.send(("frame", self._id, fr.index, fr.t, fr.led, field_img))

    def close(self, out: Path) -> list[str]:
        """Wait until every frame is drawn and every file written; the files' names."""
        return self._worker.ask(("close", self._id, Path(out)))

    def abort(self) -> None:
        """Drop the run's partial files (after the frames already handed over)."""
        if self._worker.alive():
            try:
                self._worker.ask(("abort", self._id))
                return
            except PreviewWorkerError:
                pass
        # A worker that was killed left its temporary files (render.atomic names them with
        # its pid); the final names were never written.
        for tmp in self._out.glob(f".*.{self._worker.proc.pid}.*.tmp*"):
            tmp.unlink(missing_ok=True)


# --- the worker's side ------------------------------------------------------------------------

def serve() -> None:
    """The worker: read requests from stdin until it ends, answer close and abort on stdout."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C (module doc)
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # a stray print must not land in the answers
    # Every module a request unpickles into, imported before the reader thread starts: two
    # threads importing at once can meet a module the other has half imported (Python hands
    # it over rather than deadlock), and the reader then failed on a partial `typing`.
    from . import config, leds  # noqa: F401  (a request's Config and LedStage)
    from .previews import Views

    requests = _read_ahead(sys.stdin.buffer)

    views: dict = {}
    failed: dict = {}

    def answer(status, value=None):
        try:
            data = pickle.dumps((status, value), protocol=PROTOCOL)
        except Exception:  # an exception that does not pickle: its message does
            data = pickle.dumps((status, RuntimeError(f"{type(value).__name__}: {value}")),
                                protocol=PROTOCOL)
        out.write(data)
        out.flush()

    while True:
        request = requests.get()
        if request is None:
            break
        kind, vid, *rest = request
        if kind == "open":
            cfg, stage, path = rest
            try:
                views[vid] = Views(cfg, stage, path)
            except Exception as err:
                failed[vid] = err
        elif kind == "frame":
            v = views.get(vid)
            if v is not None:
                index, t, led, field_img = rest
                try:
                    v.add(SimpleNamespace(index=index, t=t, led=led), field_img)
                except Exception as err:
                    failed[vid] = err
                    views.pop(vid).abort()
        elif kind == "close":
            v, err = views.pop(vid, None), failed.pop(vid, None)
            if err is not None or v is None:
                answer("error", err or PreviewWorkerError(f"no views {vid} in the worker"))
                continue
            try:
                files = v.close(rest[0])
            except Exception as close_err:
                v.abort()
                answer("error", close_err)
            else:
                answer("ok", files)
        elif kind == "abort":
            failed.pop(vid, None)
            v = views.pop(vid, None)
            if v is not None:
                v.abort()
            answer("ok")
    for v in views.values():  # the parent ended without closing them: nothing half-written
        v.abort()
    import gc

    gc.freeze()  # no last cycle collection on the way out (cli.main says why)


def _read_ahead(inp):
    """The requests, read on a thread of their own as they come: a frame (its field view,
    300 KB) is more than a pipe holds, and the parent must not wait while a frame is drawn.
    None after the last. At most READ_AHEAD wait: then the pipe fills and holds the parent
    back, instead of memory filling with pictures."""
    import queue
    import threading
    import traceback

    requests: queue.Queue = queue.Queue(maxsize=READ_AHEAD)

    def read():
        while True:
            try:
                requests.put(pickle.load(inp))
            except (EOFError, OSError, pickle.UnpicklingError):
                requests.put(None)
                return
            except BaseException:
                # Any other failure ends the worker too, with its traceback on stderr (the
                # parent's error line): a reader that died silently left the worker waiting
                # for requests and the parent blocked on a full pipe, for ever.
                traceback.print_exc()
                requests.put(None)
                return

    threading.Thread(target=read, daemon=True, name="preview-requests").start()
    return requests
