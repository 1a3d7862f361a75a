"""The page's commands (page -> server JSON text messages), each declared with the parameter
declarations (`params.Section` / `Param`) and checked by their validation before anything acts on
them: a number must be finite and within its declared range, a choice one of its list, a key one
of the message's. `parse` is the one way in; whatever is wrong with a message is one `BadMessage`
line, and nothing else escapes it (deep nesting, huge integers, NaN and Infinity tokens, a wrong
type at any place).

    {"cmd": "tilt", "gx": 1, "gy": 0, "source": "keys"}   gravity along sim x, y in g
    {"cmd": "push", "x": 4, "y": 2, "pull": false}        a click at a point of the box
    {"cmd": "set", "key": "sim.xsph", "value": 0.02}       a tunable (tunables.py)
    {"cmd": "record"}  {"cmd": "reset"}  {"cmd": "ping"}   ping is answered with {"type": "pong"}
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from ..errors import ConfigError
from ..params import Param, Section, _fmt, check_keys, validate_section
from . import tunables

MAX_MESSAGE_BYTES = 4096  # a command is a few dozen bytes; anything longer is refused unread
TILT_LIMIT_G = 1000.0  # a tilt beyond this is no tilt; within it the session clamps to 4 g
PAGE_SOURCES = ("page", "keys", "dial", "drag", "phone")  # who on the page tilted
COMMANDS = ("tilt", "push", "set", "record", "reset", "ping")


class BadMessage(ValueError):
    """What is wrong with one message, in one line."""


@dataclass(frozen=True)
class Command:
    cmd: str
    args: dict


def _cmd() -> Param:
    return Param("cmd", "choice", "ping", "The command", choices=COMMANDS, required=True)


def _g(name: str, axis: str) -> Param:
    return Param(name, "float", 0.0, f"Gravity along sim {axis}, in g (clamped to 4 g)", "g",
                 lo=-TILT_LIMIT_G, hi=TILT_LIMIT_G, required=True)


def declarations(box) -> dict[str, Section]:
    """Every command's message as a Section (push's point is bounded by the box)."""
    w, h = (float(v) for v in box)
    cmd = _cmd()
    return {
        "tilt": Section("tilt", "Tilt the patch.", (
            cmd, _g("gx", "x"), _g("gy", "y"),
            Param("source", "choice", "page", "Which control tilted it", choices=PAGE_SOURCES))),
        "push": Section("push", "Push (or pull) the fluid at a point.", (
            cmd, Param("x", "float", 0.0, "Point in the box", "units", lo=0.0, hi=w,
                       required=True),
            Param("y", "float", 0.0, "Point in the box", "units", lo=0.0, hi=h, required=True),
            Param("pull", "bool", False, "Pull instead of push"))),
        "set": Section("set", "Tune one parameter.", (
            cmd, Param("key", "choice", next(iter(tunables.TUNABLES)), "The parameter",
                       choices=tuple(tunables.TUNABLES), required=True),
            # The value's declaration is the key's own (tunables.param); this one only says
            # that it must be there.
            Param("value", "mapping", {}, "The new value", required=True))),
        "record": Section("record", "Start or stop a take.", (cmd,)),
        "reset": Section("reset", "Back to the initial scene.", (cmd,)),
        "ping": Section("ping", "Answered with pong.", (cmd,)),
    }


class Parser:
    """Messages of one session's box."""

    def __init__(self, box):
        self.messages = declarations(box)

    def parse(self, text) -> Command:
        """The validated command of one message, or BadMessage (one line)."""
        try:
            return self._parse(text)
        except BadMessage:
            raise
        except ConfigError as err:
            raise BadMessage(str(err)) from None
        except RecursionError:
            raise BadMessage("not a command: nested too deeply") from None
        except (ValueError, TypeError, OverflowError, MemoryError) as err:
            raise BadMessage(f"not a command: {type(err).__name__}: "
                             f"{_fmt(str(err))}") from None

    def _parse(self, text) -> Command:
        if not isinstance(text, str):
            raise BadMessage("binary messages are not commands: send JSON text")
        size = len(text.encode("utf-8", "surrogatepass"))
        if size > MAX_MESSAGE_BYTES:
            raise BadMessage(f"message of {size} bytes refused: at most {MAX_MESSAGE_BYTES}")
        try:
            # NaN and Infinity parse (as Python's json reads them) and are then refused by the
            # declaration of the field they are in, which the error names.
            msg = json.loads(text)
        except json.JSONDecodeError as err:
            raise BadMessage(f"not JSON: {err.msg} at character {err.pos}") from None
        if not isinstance(msg, dict):
            raise BadMessage(f"not a command: expected an object with a cmd, got {_fmt(msg)}")
        if "cmd" not in msg:
            raise BadMessage(f"not a command: no cmd (one of {', '.join(COMMANDS)})")
        cmd = msg["cmd"]
        if not isinstance(cmd, str) or cmd not in self.messages:
            raise BadMessage(f"unknown command {_fmt(cmd)}: one of {', '.join(COMMANDS)}")
        section = self.messages[cmd]
        if cmd == "set":
            check_keys(msg, [p.name for p in section.params], cmd)
            if "key" not in msg or "value" not in msg:
                raise BadMessage("set: give key and value")
            key = validate_section(Section("set", "", section.params[:2]),
                                   {"cmd": cmd, "key": msg["key"]}, cmd).key
            return Command(cmd, {"key": key, "value": tunables.check(key, msg["value"])})
        args = validate_section(section, msg, cmd).to_dict()
        args.pop("cmd")
        return Command(cmd, args)


__all__ = ["BadMessage", "COMMANDS", "Command", "MAX_MESSAGE_BYTES", "PAGE_SOURCES", "Parser",
           "declarations"]
