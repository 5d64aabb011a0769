"""Compile modules for a board with mpy-cross (PyPI `mpy-cross`), for the board's own .mpy
version and architecture (sys.implementation._mpy: version | sub-version << 8 | arch << 10)."""
import pathlib
import subprocess
import tempfile

from host.fleet.errors import FleetError

# MP_NATIVE_ARCH_* of py/persistentcode.h -> mpy-cross -march
ARCHS = (None, "x86", "x64", "armv6", "armv6m", "armv7m", "armv7em", "armv7emsp", "armv7emdp",
         "xtensa", "xtensawin", "rv32imc", "rv64imc")


def board_arch(mpy):
    """-march name for a board's sys.implementation._mpy (None: bytecode only)."""
    a = mpy >> 10
    return ARCHS[a] if 0 <= a < len(ARCHS) else None


def _exe():
    try:
        import mpy_cross
    except ImportError:
        raise FleetError("mpy-cross is not installed", hint="pip install mpy-cross, or deploy "
                         "without --mpy") from None
    mpy_cross.fix_perms()
    return mpy_cross.mpy_cross


def compile_file(src, name, march=None):
    """src (.py on the host) -> the .mpy bytes; name: the module's path on the board."""
    with tempfile.TemporaryDirectory(prefix="pack-mpy-") as d:
        out = pathlib.Path(d) / "m.mpy"
        cmd = [_exe(), "-o", str(out), "-s", name]
        if march:
            cmd.append("-march=" + march)
        cmd.append(str(src))
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        if r.returncode != 0:
            raise FleetError("mpy-cross %s: %s" % (name, (r.stderr or r.stdout).strip()))
        return out.read_bytes()


def check_version(data, mpy, port):
    """Refuse .mpy bytes the board cannot load (another .mpy version)."""
    # header: "M", version, arch << 2 | sub-version; a bytecode-only file has arch 0 and no
    # sub-version, and loads on any board of the same version
    native = data[2] >> 2 != 0
    have = (data[1], data[2] & 3 if native else mpy >> 8 & 3)
    want = (mpy & 0xFF, mpy >> 8 & 3)
    if mpy and have != want:
        raise FleetError("%s reads .mpy v%d.%d but mpy-cross makes v%d.%d" % (
            port, want[0], want[1], have[0], have[1]),
            hint="deploy without --mpy, or pip install the mpy-cross of the board's MicroPython")
