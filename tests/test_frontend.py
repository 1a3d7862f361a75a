"""The kept front end (taichi_pbf/frontend.py) changes nothing Taichi says: a compile error
inside a ti.func inlined at several call sites reads the same, caret lines included, with the
front end kept and stock."""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent('''
    import taichi as ti
    from taichi_pbf import frontend, runtime
    runtime.init("cpu")
    print("kept" if frontend._installed else "stock")

    @ti.func
    def twice(x):
        return x * 2

    @ti.func
    def broken(x):
        return twice(x) + not_defined_anywhere

    @ti.kernel
    def k(a: ti.i32) -> ti.i32:
        return twice(a) + twice(a + 1) + broken(a)

    try:
        k(1)
    except Exception as err:
        print(type(err).__name__)
        print(err)
''')


def compile_error(tmp_path, frontend: str) -> list[str]:
    script = tmp_path / "broken_kernel.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, TAICHI_PBF_FRONTEND=frontend,
               TI_OFFLINE_CACHE_FILE_PATH=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env,
                       timeout=300)
    return [line for line in r.stdout.splitlines() if not line.startswith("[Taichi]")]


def test_a_compile_error_reads_the_same_kept_and_stock(tmp_path):
    kept, stock = compile_error(tmp_path, "kept"), compile_error(tmp_path, "stock")
    assert kept[0] == "kept" and stock[0] == "stock"
    assert kept[1] == "TaichiNameError"
    assert kept[1:] == stock[1:]
    text = "\n".join(kept)
    assert 'line 13, in broken:' in text and "^^^^^^^^^^^^^^^^^^^^" in text


def test_module_kernels_are_not_class_kernels_and_class_kernels_still_are():
    import taichi as ti

    from taichi_pbf import frontend
    from taichi_pbf.solver import drivers

    assert frontend.install()
    assert not drivers.advance_alone._is_classkernel  # decorated inside a function
    assert not drivers.observe_parallel._is_classkernel  # in the module's body

    @ti.data_oriented
    class Doubler:
        @ti.kernel
        def twice(self, a: ti.i32) -> ti.i32:
            return a * 2

    assert Doubler.twice._is_classkernel
    assert Doubler().twice(21) == 42


def test_the_one_line_wrapper_wraps_exactly_as_textwrap():
    """Every line of the solver's sources and caret lines under them, and the edge cases
    (blank, trailing spaces, tabs, 80 and 81 characters, long words), wrap as Taichi's
    TextWrapper(width=80) wraps them."""
    from pathlib import Path

    from taichi_pbf import frontend

    root = Path(frontend.__file__).parent / "solver"
    lines = [line for f in sorted(root.glob("*.py")) for line in f.read_text().splitlines()]
    assert len(lines) > 2000
    carets = [" " * (len(t) - len(t.lstrip())) + "^" * len(t.strip()) for t in lines]
    edges = ["", " ", " " * 80, " " * 81, "x" * 80, "x" * 81, "a  b  ", "\tindented",
             "trailing\t", "a\u00a0b", "    return acc" + " " * 70, "-" * 30 + " y" * 30,
             "é" * 80, "x" * 200]
    stock, ours = textwrap.TextWrapper(width=80), frontend._OneLineWrapper(width=80)
    for text in lines + carets + edges + lines:  # the long ones again: kept
        assert ours.wrap(text) == stock.wrap(text), repr(text)
    narrow, narrow_stock = frontend._OneLineWrapper(width=30), textwrap.TextWrapper(width=30)
    assert all(narrow.wrap(t) == narrow_stock.wrap(t) for t in lines[:300])
