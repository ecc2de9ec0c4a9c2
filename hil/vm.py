"""Run a command inside a QEMU guest that has a real SocketCAN ``vcan0``.

The host kernel may lack CAN; a stock Debian kernel has it. This module downloads that kernel
package (``apt-get download``, nothing installed), builds a busybox initramfs, and boots it under
QEMU (TCG) with the host root shared read-only over 9p. The guest brings up ``vcan0`` (mtu 72, CAN
FD), chroots into the host root and runs the command there, so the project's venv is used as is.
See docs/ARCHITECTURE.md. Facts this relies on (tried on Debian 12 x86_64 hosts): a KVM guest can
hang in early boot where nested virtualisation does not work, so the guest runs under TCG; the
kernel package name is resolved through ``apt-cache depends linux-image-amd64``, never hard-coded;
vcan with mtu 72 (CANFD_MTU) carries CAN FD (Linux Documentation/networking/can.rst); the host root
is shared with QEMU's ``-virtfs`` (9p, read-only) and the guest chroots into it; a tmpfs must never
be mounted over a folder holding the venv or the checkout, it would hide them. Inside the guest
(TCG) python-can round trips take about a millisecond, so the guest is for functional lock-step
SIL, never for timing figures.

Only the standard library is used, so ``python3 -m hil.vm --prepare`` works before any venv exists.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import gzip
import hashlib
import lzma
import os
import re
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

INIT_TEMPLATE = Path(__file__).with_name("vm_init.sh")
# Top-level modules the guest needs; their dependencies are read from each .ko's modinfo.
WANTED_MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can_raw", "can_bcm", "vcan")
GUEST_RUN = "/run/activebelt"  # scratch tmpfs inside the chroot (see vm_init.sh)
GUEST_BIN = f"{GUEST_RUN}/bin"  # programs the run carries in its initramfs, inside the chroot
APT_HINT = "apt-get install -y --no-install-recommends qemu-system-x86 busybox-static"


class VmUnavailable(RuntimeError):
    """The guest could not be prepared, booted or finished; the message says why."""


@dataclass(frozen=True)
class VmAssets:
    """Cached boot files for one kernel version."""

    kernel_version: str
    package: str
    vmlinuz: Path
    initrd: Path
    kernel: Path  # what QEMU boots: vmlinux (PVH, uncompressed) if available, else vmlinuz
    modules: tuple[str, ...]


@dataclass(frozen=True)
class VmResult:
    """Outcome of one guest run; ``console_text`` is the serial console (for diagnostics)."""

    returncode: int
    stdout_text: str
    wall_s: float
    kernel_version: str
    stderr_text: str = ""
    console_text: str = ""


def host_has_vcan() -> bool:
    """True if this kernel opens CAN_RAW sockets and has an interface vcan0."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (AttributeError, OSError):
        return False
    return Path("/sys/class/net/vcan0").exists()


# ---------------------------------------------------------------- assets


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    """Run a host tool; a failure becomes VmUnavailable with the tool's output."""
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, **kw)
    except FileNotFoundError as e:
        raise VmUnavailable(f"{cmd[0]} not found ({e})") from e
    if proc.returncode:
        raise VmUnavailable(f"{shlex.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()[-800:]}")
    return proc


def _is_static_elf(path: Path) -> bool:
    """True if the ELF64 file has no PT_INTERP program header (a dynamic busybox has one)."""
    with open(path, "rb") as f:
        head = f.read(64)
        if head[:5] != b"\x7fELF\x02":
            return False
        phoff = int.from_bytes(head[32:40], "little")
        phentsize = int.from_bytes(head[54:56], "little")
        phnum = int.from_bytes(head[56:58], "little")
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    return all(int.from_bytes(table[i : i + 4], "little") != 3 for i in range(0, len(table), phentsize))


def _find_busybox() -> Path:
    busybox = Path("/bin/busybox")
    if not busybox.exists() or not _is_static_elf(busybox):
        raise VmUnavailable(f"a static /bin/busybox is needed for the guest initramfs: {APT_HINT}")
    return busybox


def _qemu() -> str:
    qemu = shutil.which("qemu-system-x86_64")
    if not qemu:
        raise VmUnavailable(f"qemu-system-x86_64 not found: {APT_HINT}")
    return qemu


def _kernel_package() -> str:
    """Versioned kernel package that linux-image-amd64 currently depends on."""
    out = _run(["apt-cache", "depends", "linux-image-amd64"]).stdout
    m = re.search(r"^\s*\|?Depends:\s*<?(linux-image-[^\s>]+)", out, re.M)
    if not m:
        raise VmUnavailable(f"no linux-image dependency in `apt-cache depends linux-image-amd64`: {out!r}")
    return m.group(1)


def _module_order(moddir: Path) -> list[Path]:
    """The .ko files for WANTED_MODULES, each after its dependencies (from modinfo ``depends=``).

    The Debian package ships no modules.dep (depmod runs at install), so read the .ko files.
    """
    index = {}
    for ko in (moddir / "kernel").rglob("*.ko*"):
        index[ko.name.split(".ko")[0].replace("-", "_")] = ko
    builtin = (moddir / "modules.builtin").read_text() if (moddir / "modules.builtin").exists() else ""
    builtin_names = {Path(line).name.split(".ko")[0].replace("-", "_") for line in builtin.split()}
    order: list[Path] = []

    def visit(name: str) -> None:
        name = name.replace("-", "_")
        if name in builtin_names or index.get(name) in order:
            return
        if name not in index:
            raise VmUnavailable(f"kernel module {name} is neither a module nor built in ({moddir.name})")
        m = re.search(rb"\x00depends=([^\x00]*)\x00", _ko_bytes(index[name]))
        for dep in m.group(1).decode().split(",") if m else []:
            if dep:
                visit(dep)
        order.append(index[name])

    for name in WANTED_MODULES:
        visit(name)
    return order


def _ko_bytes(ko: Path) -> bytes:
    """Module contents, decompressed (busybox insmod takes plain .ko files)."""
    if ko.name.endswith(".ko"):
        return ko.read_bytes()
    if ko.name.endswith(".ko.xz"):
        return lzma.decompress(ko.read_bytes())
    if ko.name.endswith(".ko.zst") and shutil.which("zstd"):
        return _run(["zstd", "-dc", str(ko)], text=False).stdout
    raise VmUnavailable(f"cannot decompress kernel module {ko} (install zstd)")


def _fetch_kernel(package: str, kdir: Path) -> None:
    """apt-get download + dpkg-deb -x the kernel; keep only vmlinuz and the needed modules."""
    work = Path(tempfile.mkdtemp(prefix="fetch-", dir=kdir.parent))
    try:
        print(f"hil.vm: downloading {package} (about 70 MB)", file=sys.stderr)
        _run(["apt-get", "download", package], cwd=work)
        debs = list(work.glob("*.deb"))
        if len(debs) != 1:
            raise VmUnavailable(f"apt-get download {package} left {debs}")
        root = work / "root"
        _run(["dpkg-deb", "-x", str(debs[0]), str(root)])
        vmlinuz = sorted(root.glob("boot/vmlinuz-*"))
        moddirs = sorted(root.glob("lib/modules/*")) + sorted(root.glob("usr/lib/modules/*"))
        if not vmlinuz or not moddirs:
            raise VmUnavailable(f"{package} holds no boot/vmlinuz-* or lib/modules/*")
        stage = work / "stage"
        (stage / "modules").mkdir(parents=True)
        shutil.copy(vmlinuz[0], stage / "vmlinuz")
        config = vmlinuz[0].with_name(vmlinuz[0].name.replace("vmlinuz-", "config-"))
        if config.exists() and "\nCONFIG_PVH=y\n" in config.read_text():
            _extract_vmlinux(stage / "vmlinuz", stage / "vmlinux")
        names = []
        for ko in _module_order(moddirs[0]):
            name = ko.name.split(".ko")[0] + ".ko"
            (stage / "modules" / name).write_bytes(_ko_bytes(ko))
            names.append(name)
        (stage / "modules.order").write_text("\n".join(names) + "\n")
        (stage / "version").write_text(moddirs[0].name + "\n")
        stage.rename(kdir)  # atomic: a half-fetched kernel never looks cached
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _extract_vmlinux(vmlinuz: Path, vmlinux: Path) -> None:
    """Decompress the ELF kernel out of a bzImage (as scripts/extract-vmlinux does).

    Under TCG the kernel's own XZ decompression takes about 6 s of every boot; QEMU boots the
    uncompressed ELF directly through its PVH entry point instead.
    """
    image = vmlinuz.read_bytes()
    for magic, decompress in [
        (b"\xfd7zXZ\x00", lambda b: lzma.LZMADecompressor(lzma.FORMAT_XZ).decompress(b)),
        (b"\x1f\x8b\x08", lambda b: zlib.decompressobj(31).decompress(b)),
    ]:
        at = image.find(magic)
        if at < 0:
            continue
        with contextlib.suppress(lzma.LZMAError, zlib.error):
            elf = decompress(image[at:])
            if elf[:4] == b"\x7fELF":
                vmlinux.write_bytes(elf)
                return


def _cpio_newc(entries: list[tuple[str, int, bytes, int, int]]) -> bytes:
    """A newc cpio archive from (name, mode, data, rdev_major, rdev_minor) entries."""
    out = bytearray()
    for ino, (name, mode, data, major, minor) in enumerate([*entries, ("TRAILER!!!", 0, b"", 0, 0)], 1):
        fields = (ino, mode, 0, 0, 1, 0, len(data), 0, 0, major, minor, len(name) + 1, 0)
        out += b"070701" + b"".join(b"%08X" % v for v in fields) + name.encode() + b"\x00"
        out += b"\x00" * (-len(out) % 4) + data
        out += b"\x00" * (-len(out) % 4)
    return bytes(out)


def _build_initrd(kdir: Path, busybox: Path) -> Path:
    """initrd-<hash>.gz for this kernel; rebuilt whenever /init, busybox or the modules change."""
    init = INIT_TEMPLATE.read_bytes()
    names = (kdir / "modules.order").read_text().split()
    bb = busybox.read_bytes()
    key = hashlib.sha256(init + bb + "\n".join(names).encode()).hexdigest()[:12]
    initrd = kdir / f"initrd-{key}.gz"
    if initrd.exists():
        return initrd
    for old in kdir.glob("initrd-*.gz"):
        old.unlink()
    entries = [("dev", 0o40755, b"", 0, 0), ("dev/console", 0o20600, b"", 5, 1)]
    entries += [(d, 0o40755, b"", 0, 0) for d in ("bin", "modules", "proc", "sys", "host")]
    entries += [("bin/busybox", 0o100755, bb, 0, 0), ("init", 0o100755, init, 0, 0)]
    entries += [("modules.order", 0o100644, "\n".join(names).encode() + b"\n", 0, 0)]
    entries += [(f"modules/{n}", 0o100644, (kdir / "modules" / n).read_bytes(), 0, 0) for n in names]
    tmp = initrd.with_suffix(".tmp")
    tmp.write_bytes(gzip.compress(_cpio_newc(entries), compresslevel=1))
    tmp.rename(initrd)
    return initrd


def ensure_vm_assets(cache_dir: Path | None = None) -> VmAssets:
    """Kernel + initramfs for the current Debian kernel, fetched and built once per version.

    Cache: ``cache_dir``, else ``$ACTIVEBELT_VM_CACHE``, else ``~/.cache/activebelt/vm``.
    """
    _qemu()
    busybox = _find_busybox()
    env_cache = os.environ.get("ACTIVEBELT_VM_CACHE")
    cache = Path(cache_dir or env_cache or Path.home() / ".cache/activebelt/vm")
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # concurrent test runs share one download
        try:
            package = _kernel_package()
        except VmUnavailable as e:
            # Offline or no apt lists: fall back to the newest kernel already cached.
            cached = sorted(cache.glob("*/vmlinuz"), key=lambda p: p.stat().st_mtime)
            if not cached:
                raise VmUnavailable(f"{e} (run apt-get update)") from e
            package = "linux-image-" + cached[-1].parent.name
        kdir = cache / package.removeprefix("linux-image-")
        if not (kdir / "vmlinuz").exists():
            _fetch_kernel(package, kdir)
        initrd = _build_initrd(kdir, busybox)
    return VmAssets(
        kernel_version=(kdir / "version").read_text().strip(),
        package=package,
        vmlinuz=kdir / "vmlinuz",
        initrd=initrd,
        kernel=kdir / "vmlinux" if (kdir / "vmlinux").exists() else kdir / "vmlinuz",
        modules=tuple((kdir / "modules.order").read_text().split()),
    )


# ---------------------------------------------------------------- running


def _guest_env(cwd: str, env: dict[str, str] | None) -> dict[str, str]:
    """Environment of the command: a clean base with the venv's bin first, then ``env`` on top."""
    venv = sys.prefix if sys.prefix != sys.base_prefix else None
    if venv is None and (Path(cwd) / ".venv/bin").is_dir():
        venv = str(Path(cwd) / ".venv")
    path = "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    base = {
        "PATH": f"{venv}/bin:{path}" if venv else path,
        "HOME": f"{GUEST_RUN}/home",  # the host root is read-only; tools may write to HOME
        "TMPDIR": f"{GUEST_RUN}/tmp",
        "LANG": "C.UTF-8",
        "PYTHONDONTWRITEBYTECODE": "1",
        "MPLBACKEND": "Agg",
        "ACTIVEBELT_IN_VM": "1",
    }
    if venv:
        base["VIRTUAL_ENV"] = venv
    return base | (env or {})


def _tail(text: str, n: int = 25) -> str:
    return "\n".join(text.splitlines()[-n:])


def run_in_vm(
    argv: list[str],
    *,
    cwd: str,
    env: dict[str, str] | None = None,
    out_dir: Path,
    timeout_s: float = 600,
    smp: int = 2,
    mem_mb: int = 1024,
    cpu: str = "max",
    programs: dict[str, Path] | None = None,
) -> VmResult:
    """Boot the guest, run ``argv`` in ``cwd`` inside a chroot of the host root, power off.

    ``cpu`` is QEMU's ``-cpu`` model: the default TCG model (qemu64) lacks SSE4.2/POPCNT and NumPy 2
    dies with "Illegal instruction" at import, so the guest gets ``max`` (x86-64-v3, AVX2).

    ``out_dir`` (created if missing) is writable inside the guest at the same path; everything
    else of the host is read-only. A writable scratch tmpfs is at /run/activebelt (TMPDIR, HOME).
    ``programs`` (name -> host file) are carried in the guest's initramfs (an archive appended to
    the cached one for this run only) and are at ``GUEST_BIN/name`` inside the chroot, executable:
    a static program (the C firmware) runs there without anything of the host.

    Returns the exit status and output; raises VmUnavailable if the guest cannot boot, fails to
    set up, or does not finish within ``timeout_s`` (boot included).
    """
    if not argv:
        raise ValueError("argv is empty")
    if not Path(cwd).is_dir():
        raise FileNotFoundError(f"cwd {cwd} does not exist on the host")
    assets = ensure_vm_assets()
    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="activebelt-vm-") as tmp:
        job = Path(tmp) / "job"
        job.mkdir()
        (job / "config").write_text(f"OUT_DIR={shlex.quote(str(out_dir))}\n")
        assigns = " ".join(shlex.quote(f"{k}={v}") for k, v in _guest_env(cwd, env).items())
        (job / "run.sh").write_text(
            f"cd {shlex.quote(cwd)} || exit 125\nexec env -i {assigns} {shlex.join(argv)}\n"
        )
        initrd = _with_programs(assets.initrd, programs or {}, Path(tmp))
        console = Path(tmp) / "console.log"
        virtfs = "local,security_model=none,multidevs=remap"
        job_opt, out_opt = (str(p).replace(",", ",,") for p in (job, out_dir))  # QEMU escapes commas
        cmd = [
            _qemu(), "-accel", "tcg,thread=multi", "-cpu", cpu, "-m", str(mem_mb), "-smp", str(smp),
            "-nographic", "-no-reboot", "-nic", "none",
            "-kernel", str(assets.kernel), "-initrd", str(initrd),
            "-append", "console=ttyS0 panic=-1 quiet",
            "-virtfs", f"{virtfs},path=/,mount_tag=hostroot,readonly=on",
            "-virtfs", f"{virtfs},path={job_opt},mount_tag=job",
            "-virtfs", f"{virtfs},path={out_opt},mount_tag=outdir",
        ]  # fmt: skip
        t0 = time.monotonic()
        with open(console, "wb") as log:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                raise VmUnavailable(f"guest did not finish in {timeout_s:g} s") from None
            finally:
                if proc.poll() is None:  # timeout or Ctrl-C: never leave a QEMU behind
                    proc.kill()
                    proc.wait()
        wall_s = time.monotonic() - t0
        console_text = console.read_text(errors="replace")
        rc_file = job / "rc"
        if not rc_file.exists():
            raise VmUnavailable(
                f"guest ended without running the command (qemu exit {proc.returncode}); "
                f"console:\n{_tail(console_text)}"
            )
        kernel = job / "kernel"
        return VmResult(
            returncode=int(rc_file.read_text().strip()),
            stdout_text=(job / "stdout").read_text(errors="replace"),
            wall_s=wall_s,
            kernel_version=kernel.read_text().strip() if kernel.exists() else assets.kernel_version,
            stderr_text=(job / "stderr").read_text(errors="replace"),
            console_text=console_text,
        )


def _with_programs(initrd: Path, programs: dict[str, Path], tmp: Path) -> Path:
    """``initrd`` with a second gzip'd cpio archive holding ``programs`` as ``firmware/NAME``
    appended (the kernel unpacks concatenated archives in order); ``initrd`` itself if none."""
    if not programs:
        return initrd
    entries = [("firmware", 0o40755, b"", 0, 0)]
    for name, path in programs.items():
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ValueError(f"program name {name!r}: letters, digits, '_', '.', '-' only")
        try:
            entries.append((f"firmware/{name}", 0o100755, Path(path).read_bytes(), 0, 0))
        except OSError as exc:
            raise VmUnavailable(f"program {name} for the guest: {exc}") from None
    out = tmp / "initrd-run.gz"
    out.write_bytes(initrd.read_bytes() + gzip.compress(_cpio_newc(entries), compresslevel=1))
    return out


# The --check probe: stdlib sockets only, two sockets on vcan0, one classical and one FD+BRS frame.
_CHECK_PY = r"""
import socket, struct
ifname = "vcan0"
print("vcan0 mtu", open("/sys/class/net/vcan0/mtu").read().strip())
tx, rx = (socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) for _ in range(2))
for s in (tx, rx):
    s.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FD_FRAMES, 1)
    s.bind((ifname,))
rx.settimeout(5)
tx.send(struct.pack("=IB3x8s", 0x123, 8, bytes(range(8))))
tx.send(struct.pack("=IBB2x64s", 0x456, 32, 0x01, bytes(range(32))))
c = rx.recv(72)
f = rx.recv(72)
cid, clen = struct.unpack_from("=IB", c)
fid, flen, flags = struct.unpack_from("=IBB", f)
ok_c = len(c) == 16 and cid == 0x123 and clen == 8
ok_f = len(f) == 72 and fid == 0x456 and flen == 32 and flags & 0x01
print("classical frame", "ok" if ok_c else "FAILED")
print("CAN FD frame (32 bytes, BRS)", "ok" if ok_f else "FAILED")
raise SystemExit(0 if ok_c and ok_f else 1)
"""


def main(argv: list[str] | None = None) -> int:
    """CLI: ``python -m hil.vm --check``, ``--prepare`` or ``-- CMD ARGS...``."""
    ap = argparse.ArgumentParser(prog="python -m hil.vm", description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="boot, report kernel, vcan0 and CAN FD")
    ap.add_argument("--prepare", action="store_true", help="fetch the kernel, build the initramfs")
    ap.add_argument("--out", type=Path, default=Path("out/vm"), help="writable output folder")
    ap.add_argument("--timeout", type=float, default=600, help="seconds for boot + command")
    ap.add_argument("cmd", nargs=argparse.REMAINDER, help="-- command to run in the guest")
    args = ap.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    try:
        if args.prepare:
            assets = ensure_vm_assets()
            print(f"kernel {assets.kernel_version}: {assets.kernel}, {assets.initrd}")
            print("modules:", " ".join(assets.modules))
            return 0
        if args.check:
            res = run_in_vm(
                [sys.executable, "-c", _CHECK_PY], cwd="/", out_dir=args.out, timeout_s=args.timeout
            )
            print(f"kernel {res.kernel_version}, guest wall {res.wall_s:.1f} s")
            print(res.stdout_text + res.stderr_text, end="")
            return res.returncode
        if not cmd:
            ap.error("give --check, --prepare or -- CMD...")
        res = run_in_vm(cmd, cwd=os.getcwd(), out_dir=args.out, timeout_s=args.timeout)
    except VmUnavailable as e:
        print(f"hil.vm: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(res.stdout_text)
    sys.stderr.write(res.stderr_text)
    return res.returncode


if __name__ == "__main__":
    sys.exit(main())
