"""Network outputs: LED frames to a real matrix over DDP (`ddp`), and the one reader of the
`HOST[:PORT]` addresses they go to (`target`)."""

from .ddp import DdpSender, TolerantSender, ddp_payload, play
from .target import ddp_target, host_port

__all__ = ["DdpSender", "TolerantSender", "ddp_payload", "ddp_target", "host_port", "play"]
