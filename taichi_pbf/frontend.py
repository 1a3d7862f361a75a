"""Taichi's Python front end, made to do once per process what it does once per call site.

Taichi 1.7.4 turns every kernel into its intermediate representation in each process, even
when the compiled kernel then comes from the offline cache (the cache key is computed from
that representation). It inlines a `ti.func` by re-reading the function's source at every
call site (inspect's tokenizer, a `textwrap.fill` of every line, a dedent) and gives every
name and call a position message formatted with `textwrap` (the excerpt with carets shown in
a compile error). The solver's per-frame kernel inlines its functions at 363 call sites, from
about 60 functions: re-reading and re-formatting cost about half of its 1.1-1.4 s of front-end
time here (docs/performance.md).

`install` keeps those results per function, per line and per source position, wraps the
position messages' lines that fit in one line without `textwrap` (the same lines), and answers
for a kernel decorated in a module's body at once that it is not a class kernel (Taichi asks
`inspect` about every kernel as it is decorated; `taichi_pbf.solver` installs it before its
kernels are). Nothing else changes: the same source text, the same trees (parsed anew at each
call site, since the builder writes into them), the same position messages, so the same
kernels and cache keys.
Only for the Taichi version this was read against; `TAICHI_PBF_FRONTEND=stock` leaves Taichi
as it is (to compare, or if a kernel's compile error looks wrong).
"""

from __future__ import annotations

import functools
import os
import sys
import textwrap

FOR_VERSION = (1, 7, 4)
ENV = "TAICHI_PBF_FRONTEND"
_installed = False


class _Textwrap:
    """The two `textwrap` functions the kernel front end calls, kept per argument; any other
    attribute is the module's own."""

    fill = staticmethod(functools.lru_cache(maxsize=None)(textwrap.fill))
    dedent = staticmethod(functools.lru_cache(maxsize=None)(textwrap.dedent))

    def __getattr__(self, name):
        return getattr(textwrap, name)


class _OneLineWrapper(textwrap.TextWrapper):
    """Taichi's position messages wrap every source line and caret line they show (about
    12,000 for the per-frame kernel), and most fit in one: then the wrapped line is the text
    without its trailing spaces, or nothing for a blank one, which is all that is computed
    here. A longer line is wrapped by textwrap once per text (a source line is wrapped again
    for every node on it). A wrapper set otherwise than Taichi's (width 80, every other
    setting textwrap's default) goes through textwrap every time."""

    def wrap(self, text):
        if vars(self) != _TAICHIS_SETTINGS:
            return super().wrap(text)
        if len(text) <= self.width and text.isprintable():
            line = text.rstrip(" ")
            return [line] if line else []
        return list(_wrapped_at_80(text))


_TAICHIS_SETTINGS = vars(textwrap.TextWrapper(width=80))


@functools.cache
def _wrapped_at_80(text: str) -> tuple[str, ...]:
    return tuple(textwrap.TextWrapper(width=80).wrap(text))


def install() -> bool:
    """Make the front end keep its per-function work (idempotent); False where it is left
    stock (another Taichi version, or TAICHI_PBF_FRONTEND=stock)."""
    global _installed
    if _installed:
        return True
    if os.environ.get(ENV, "") == "stock":
        return False
    import taichi as ti
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils

    if tuple(ti.__version__) != FOR_VERSION:
        return False
    # Source files do not change while a process runs, so a function's source lines are the
    # same at every call site.
    kernel_impl.getsourcelines = functools.lru_cache(maxsize=None)(kernel_impl.getsourcelines)
    kernel_impl.getsourcefile = functools.lru_cache(maxsize=None)(kernel_impl.getsourcefile)
    kernel_impl.textwrap = _Textwrap()
    ast_transformer_utils.TextWrapper = _OneLineWrapper
    context = ast_transformer_utils.ASTTransformerContext
    context.get_pos_info = _positions_kept(context.get_pos_info)
    kernel_impl._inside_class = _module_level_first(kernel_impl._inside_class)
    _installed = True
    return True


def _module_level_first(stock):
    """`_inside_class` (is a kernel being decorated in a class body?) answered at once for a
    kernel decorated in a module's body: never. Taichi reads the source line of the frame
    above the decorator's caller through `inspect.getframeinfo`, which first looks that frame's
    module up among every module loaded; for a module-level kernel that frame is the importer's
    (importlib's, frozen), so the lookup fails after about 1 ms and the answer is False: 85
    kernels, about 0.05-0.1 s of every import of the solver. Any other caller is asked as
    before."""

    def inside_class(level_of_class_stackframe):
        try:
            caller = sys._getframe(level_of_class_stackframe - 1)
        except ValueError:
            caller = None
        if caller is not None and caller.f_code.co_name == "<module>":
            return False
        return stock(level_of_class_stackframe + 1)  # + 1: this frame

    return inside_class


def _positions_kept(stock):
    """`get_pos_info` kept per source position: its message depends only on the file, the
    function's first line and indent, the node's kind and its span (and, for a block, its
    first statement's line), all in the key."""
    kept: dict = {}

    def get_pos_info(ctx, node):
        body = getattr(node, "body", None)
        key = (ctx.file, ctx.lineno_offset, ctx.indent, ctx.func.func.__name__,
               type(node).__name__, node.lineno, node.col_offset, node.end_lineno,
               node.end_col_offset, body[0].lineno if isinstance(body, list) and body else None)
        msg = kept.get(key)
        if msg is None:
            msg = kept[key] = stock(ctx, node)
        return msg

    return get_pos_info
