"""Where the pack's secrets live: the user's config folder, never the repository.

    home()                      $PACK_HOME, else $XDG_CONFIG_HOME/robotic-pack, else
                                ~/.config/robotic-pack
    ensure_home() -> path       created (0700), refused inside a git work tree
    write_secret(path, text)    0600, written whole (temp file + rename)
    create_key(path) / load_key(path) -> 32 bytes; key_id(key) -> 8 hex digits (not secret)

Layout of the folder (all 0600 files in 0700 folders):
    key.hex                     the pack key, 64 hex digits
    pack.toml                   copy of the provisioned pack file (no secrets in it)
    robots/pack-<id>/           config.json (holds the WiFi password) + key.hex: what goes on
                                robot <id> as /config.json and /key.hex
    known.json                  the robots `pack discover` found last (addresses)
    logs/                       `pack monitor` console logs
"""
import hashlib
import os
import pathlib
import stat

from host.fleet.errors import FleetError

KEY_LEN = 32  # bytes
ENV = "PACK_HOME"


def home():
    p = os.environ.get(ENV)
    if p:
        return pathlib.Path(p).expanduser().absolute()
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    return pathlib.Path(base).absolute() / "robotic-pack"


def git_work_tree(path):
    """The enclosing git work tree of path (a folder with .git), or None."""
    p = pathlib.Path(path).absolute()
    for d in (p, *p.parents):
        if (d / ".git").exists():
            return d
    return None


def refuse_repo(path):
    tree = git_work_tree(path)
    if tree is not None:
        raise FleetError("refusing to keep secrets in %s: it is inside the git work tree %s"
                         % (path, tree), hint="set %s to a folder outside any repository, "
                         "e.g. ~/.config/robotic-pack" % ENV)


def _private_dir(p):
    """Make folder p, and every folder between it and the pack home, 0700."""
    p = pathlib.Path(p).absolute()
    p.mkdir(mode=0o700, parents=True, exist_ok=True)
    h = home()
    for d in (p, *p.parents):
        if d != h and h not in d.parents:
            break
        if stat.S_IMODE(d.stat().st_mode) != 0o700:
            os.chmod(d, 0o700)


def ensure_home(sub=None):
    h = home()
    refuse_repo(h)
    _private_dir(h)
    if sub:
        d = h / sub
        _private_dir(d)
        return d
    return h


def write_secret(path, text):
    """Write text to path with mode 0600 from the first byte on (no window of wider access)."""
    path = pathlib.Path(path)
    refuse_repo(path.parent)
    _private_dir(path.parent)
    tmp = path.with_name(".%s.tmp%d" % (path.name, os.getpid()))
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, text.encode())
    finally:
        os.close(fd)
    os.replace(tmp, path)


def exposed_mode(p):
    """The mode of file p if others (group or world) can read or write it: its mode grants it
    and every folder above it lets them through; else None. (A 0644 key inside the 0700 pack
    home is out of their reach; the same key in /tmp is not.)"""
    p = pathlib.Path(p)
    try:
        mode = stat.S_IMODE(p.stat().st_mode)
        parents = [stat.S_IMODE(d.stat().st_mode) for d in p.resolve().parents]
    except OSError:
        return None
    for rw, x in ((0o006, 0o001), (0o060, 0o010)):  # others, group
        if mode & rw and all(m & x for m in parents):
            return mode
    return None


def check_private(path):
    """The one rule for secrets, the relay's as the pack commands': others must not reach it."""
    mode = exposed_mode(path)
    if mode is not None:
        raise FleetError("%s is readable by others (mode %04o)" % (path, mode),
                         hint="chmod 600 %s" % path)


def create_key(path):
    key = os.urandom(KEY_LEN)
    write_secret(path, key.hex() + "\n")
    return key


def load_key(path=None):
    path = pathlib.Path(path) if path else home() / "key.hex"
    try:
        text = path.read_text().strip()
    except OSError as e:
        raise FleetError("no pack key at %s (%s)" % (path, e.strerror),
                         hint="run `pack provision --pack pack.toml` first") from None
    check_private(path)
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_LEN or not any(key):
        raise FleetError("%s: must hold %d hex digits of a non-zero key" % (path, 2 * KEY_LEN),
                         hint="`pack provision --new-key` makes a new one (then deploy again)")
    return key


def key_id(key):
    """A short name for a key that tells keys apart without revealing them."""
    return hashlib.sha256(b"robotic-pack key id" + bytes(key)).hexdigest()[:8]
