"""What Taichi's LLVM compiles the solver for on this CPU: the widest float vector and whether
indexed loads become vector gathers, read from the optimised IR of two probe kernels.

    python benchmarks/llvm_target.py          # prints one JSON line

Taichi 1.7.4 optimises every CPU kernel for the host CPU *by name* (its target machine gets
`llvm::sys::getHostCPUName()` and no feature string), so the vectoriser's cost model is that
of the CPU its LLVM 15 recognises. A CPU that LLVM 15 does not know (the AMD EPYC of family
0x1A, Zen 5, that this project measured on in December 2026) is "generic": the SSE2 baseline,
4 floats a vector and no gathers, whatever the chip itself has (AVX-512 there). A known CPU gets
its own: an Intel Xeon with AVX-512, 8 or 16 and gathers. The solver's neighbour loops read
their neighbours by index, so on a "generic" CPU they run scalar (docs/performance.md,
"Per CPU"). bench.py puts this line beside its figures.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

PROBE = r"""
import taichi as ti
ti.init(arch=ti.cpu, fast_math=True, offline_cache=False, log_level=ti.ERROR,
        print_kernel_llvm_ir_optimized=True)

@ti.kernel
def contiguous(x: ti.types.ndarray(ti.f32, ndim=1), out: ti.types.ndarray(ti.f32, ndim=1),
               m: int):
    for i in range(out.shape[0]):
        s = 0.0
        for q in range(m):
            s += x[i * m + q] * 2.0
        out[i] = s

@ti.kernel
def indexed(x: ti.types.ndarray(ti.f32, ndim=1), idx: ti.types.ndarray(ti.i32, ndim=1),
            out: ti.types.ndarray(ti.f32, ndim=1), m: int):
    for i in range(out.shape[0]):
        s = 0.0
        for q in range(m):
            s += x[idx[i * m + q]] * 2.0
        out[i] = s

import numpy as np
contiguous(np.ones(1000, np.float32), np.zeros(10, np.float32), 100)
indexed(np.ones(1000, np.float32), np.zeros(1000, np.int32), np.zeros(10, np.float32), 100)
"""


def cpu_id() -> dict:
    """Vendor, family and model as the kernel reports them (the model name alone, "AMD EPYC",
    does not say which generation)."""
    out = {"vendor": None, "family": None, "model": None, "avx512f": False, "avx2": False}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "vendor_id" and out["vendor"] is None:
            out["vendor"] = value
        elif key == "cpu family" and out["family"] is None:
            out["family"] = int(value)
        elif key == "model" and out["model"] is None:
            out["model"] = int(value)
        elif key == "flags":
            flags = set(value.split())
            out["avx512f"], out["avx2"] = "avx512f" in flags, "avx2" in flags
            break
    return out


def probe(timeout: float = 300.0) -> dict:
    """{"vector_bits": widest float vector in the contiguous loop (32: none), "gathers":
    whether the indexed loop vectorised with gathers, plus cpu_id()}; vector_bits None when
    the probe could not run."""
    result = {"vector_bits": None, "gathers": None, **cpu_id()}
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "probe.py"  # Taichi reads a kernel's source from its file
        script.write_text(PROBE)
        try:
            subprocess.run([sys.executable, str(script)], cwd=tmp, capture_output=True,
                           timeout=timeout, env=dict(os.environ, TI_LOG_LEVEL="error"))
        except (OSError, subprocess.SubprocessError):
            return result
        files = sorted(Path(tmp).glob("taichi_kernel_cpu_llvm_ir_optimized_*.ll"))
        if len(files) < 2:
            return result
        # The two kernels compile in order; each file is one kernel's module.
        widths = [int(n) for n in re.findall(r"<(\d+) x float>", files[0].read_text())]
        result["vector_bits"] = 32 * max(widths, default=1)
        result["gathers"] = "masked.gather" in files[1].read_text()
    return result


if __name__ == "__main__":
    print(json.dumps(probe()))
