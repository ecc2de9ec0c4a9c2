"""Another CPU, emulated: the design and every file generated from it are the same bytes under other
OpenBLAS kernels and thread counts, and the C core is the Python core's twin under each of them.

OpenBLAS picks its kernels per CPU at load time; ``OPENBLAS_CORETYPE`` forces another one (any
kernel whose instructions this CPU has) and ``OPENBLAS_NUM_THREADS`` the thread count. Each
configuration makes the one design in a fresh process with an empty build cache and writes
``design.json``, the rt table module and every C file (tables with the fused observer matrices,
reference step, core, codecs); all must equal each other byte for byte, and the table module must equal
the shipped ``rt/_generated/design_tables.py``. What makes this hold is in ``sim.design.canonical``.

The kernels tried are those this CPU can run, at least two: Prescott (SSE3, every x86-64) and the
widest of Sandybridge (AVX), Haswell (AVX2) and SkylakeX (AVX-512) it has, plus the next widest.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "rt" / "_generated" / "design_tables.py"

_MAKE = r"""
import sys
from pathlib import Path
from activebelt.subparsers.codegen import generate
from sim.codegen.c_firmware import render_sources
from sim.codegen.py_tables import ONE_DESIGN
from sim.design.design_file import make_design
from sim.design.json_file import design_text
from rt.config import load_design

out = Path(sys.argv[1])
# the kernel OpenBLAS took (numpy's bundled scipy-openblas), beside the files: each kernel says its name
import ctypes, glob, os, numpy
core = "unknown"
libs = os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs")
for lib in glob.glob(os.path.join(libs, "*openblas*.so*")):
    for sym in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
        fn = getattr(ctypes.CDLL(lib), sym, None)
        if fn is not None:
            fn.restype = ctypes.c_char_p
            core = fn().decode()
            break
Path(sys.argv[2]).write_text(core)
d = make_design(None)
out.mkdir(parents=True, exist_ok=True)
(out / "design.json").write_text(design_text(d))
generate(d, ONE_DESIGN, out / "codegen")
for name, text in sorted(render_sources(load_design(d)).items()):
    (out / "core" / name).parent.mkdir(exist_ok=True)
    (out / "core" / name).write_text(text)
"""


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def kernels() -> list[str]:
    """OpenBLAS kernels this CPU can run, widest last (Prescott always)."""
    flags = _cpu_flags()
    ks = ["Prescott"]
    if "avx" in flags:
        ks.append("Sandybridge")
    if "avx2" in flags and "fma" in flags:
        ks.append("Haswell")
    if {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags:
        ks.append("SkylakeX")
    return ks


def configurations() -> list[tuple[str, int]]:
    """(kernel, threads): the widest kernel with 1 thread, the next with 2, Prescott with 1."""
    ks = kernels()
    confs = [(ks[-1], 1)]
    if len(ks) > 2:
        confs.append((ks[-2], 2))
    confs.append(("Prescott", 2 if len(ks) <= 2 else 1))
    return confs


def _env(kernel: str, threads: int, cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OPENBLAS_", "OMP_"))}
    env.update(OPENBLAS_CORETYPE=kernel, OPENBLAS_NUM_THREADS=str(threads), ACTIVEBELT_CACHE=str(cache),
               PYTHONHASHSEED="0")
    return env


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``(files, cores)``: {(kernel, threads): {relative path: bytes}} and {(kernel, threads): the
    kernel OpenBLAS reported} for every configuration, made in parallel."""
    procs = {}
    base = tmp_path_factory.mktemp("kernels")
    for kernel, threads in configurations():
        out = base / f"{kernel}-{threads}"
        cache = base / f"cache-{kernel}-{threads}"  # empty: the plant library is built anew
        procs[(kernel, threads)] = (out, subprocess.Popen(
            [sys.executable, "-c", _MAKE, str(out), str(base / f"{kernel}-{threads}.core")], cwd=ROOT,
            env=_env(kernel, threads, cache), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    files, cores = {}, {}
    for conf, (out, p) in procs.items():
        _, err = p.communicate(timeout=1200)
        assert p.returncode == 0, f"{conf}: {err[-2000:]}"
        files[conf] = _files(out)
        cores[conf] = (base / f"{conf[0]}-{conf[1]}.core").read_text()
    return files, cores


@pytest.fixture(scope="module")
def made(runs):
    return runs[0]


def test_each_configuration_really_ran_another_kernel(runs):
    """Without this the same files would prove nothing: numpy's OpenBLAS names the kernel it took, and
    each kernel asked for gives another name (Prescott's is Katmai's in this OpenBLAS)."""
    cores = runs[1]
    assert "unknown" not in cores.values(), cores
    by_kernel = {kernel: core for (kernel, _), core in cores.items()}
    assert len(set(by_kernel.values())) == len(by_kernel), cores


def test_at_least_two_kernels_and_two_thread_counts():
    confs = configurations()
    assert len({k for k, _ in confs}) >= 2 and len({t for _, t in confs}) >= 2, confs


def test_every_kernel_and_thread_count_makes_the_same_files(made):
    (ref_conf, ref), *others = made.items()
    assert {"design.json", "codegen/design_tables.py", "core/ab_core.c"} <= set(ref)
    for conf, files in others:
        assert set(files) == set(ref), (conf, ref_conf)
        differ = [name for name in ref if files[name] != ref[name]]
        assert not differ, f"{conf} and {ref_conf} differ in {differ}"


def test_the_shipped_tables_are_what_every_kernel_makes(made):
    for conf, files in made.items():
        assert files["codegen/design_tables.py"] == SHIPPED.read_bytes(), (
            f"{conf}: rt/_generated/design_tables.py is not what this CPU makes: run "
            f"`python -m sim.codegen.py_tables`")


@pytest.mark.parametrize("kernel", kernels())
def test_the_c_core_is_the_python_cores_twin_under_each_kernel(kernel, tmp_path):
    """The exact twin tests of tests/test_c_core.py (closed loops, faults, device inputs, attacks) in a
    process with this kernel, on the synthetic designs (the one design's closed loop on the real
    plant runs the same core code and is twinned in the suite's own process: under each kernel it
    would add a design of about a minute per kernel and test nothing more of the arithmetic)."""
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly",
         "tests/test_c_core.py", "-k", "(agrees or same or matches) and not one_design"],
        cwd=ROOT, env=_env(kernel, 1, tmp_path / "cache"), capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert " passed" in proc.stdout and " failed" not in proc.stdout
